"""Peer timing for the eigenbasis benchmark: SciPy's shift-invert eigsh on the matrices that
bench/eigen.rs exported (same W, same mass, same shift sigma), and the agreement of the
eigenvalues with ours. Wall and CPU seconds (time.process_time: all threads of this process).

Usage: cargo bench --bench eigen -- --export target/eigen_mats
       PY=$(bench/venv.sh); "$PY" bench/peer_eigsh.py target/eigen_mats [--k 200,500]
"""
import glob
import json
import os
import sys
import time

import numpy as np
import scipy
import scipy.sparse as sp
from scipy.sparse.linalg import eigsh


def main():
    args = sys.argv[1:]
    ks = None
    if "--k" in args:
        i = args.index("--k")
        ks = [int(x) for x in args[i + 1].split(",")]
        del args[i : i + 2]
    if not args:
        print(__doc__)
        return
    d = args[0]
    print(f"scipy {scipy.__version__}, numpy {np.__version__}")
    print("| shape | n | k | eigsh time (s) | eigsh CPU (s) | ours (s, from the export) | ours CPU (s) | ratio eigsh/ours (wall) | ratio (CPU) | max rel. |λ − λ_ours| |")
    print("|---|---|---|---|---|---|---|---|---|---|")
    for meta_path in sorted(glob.glob(os.path.join(d, "*.json"))):
        tag = meta_path[: -len(".json")]
        meta = json.load(open(meta_path))
        n = meta["n"]
        colptr = np.fromfile(tag + ".colptr", dtype="<u8").astype(np.int64)
        rowidx = np.fromfile(tag + ".rowidx", dtype="<u8").astype(np.int64)
        val = np.fromfile(tag + ".val", dtype="<f8")
        mass = np.fromfile(tag + ".mass", dtype="<f8")
        W = sp.csc_matrix((val, rowidx, colptr), shape=(n, n))
        A = sp.diags(mass).tocsc()
        sigma = meta["sigma"]
        for k in ks or sorted(int(key.split("_")[1]) for key in meta if key.startswith("values_")):
            t = time.perf_counter()
            c = time.process_time()
            vals, vecs = eigsh(W, k=k, M=A, sigma=sigma, which="LM")
            secs = time.perf_counter() - t
            cpu = time.process_time() - c
            vals = np.sort(vals)
            ours = np.array(meta.get(f"values_{k}", []))
            diff = float("nan")
            if len(ours) == k:
                nz = np.abs(vals) > 1e-8 * vals[-1]
                diff = np.max(np.abs(vals[nz] - ours[nz]) / np.abs(vals[nz]))
            our_s = meta.get(f"seconds_{k}", float("nan"))
            our_c = meta.get(f"cpu_seconds_{k}", float("nan"))
            print(
                f"| {meta['shape']} | {n} | {k} | {secs:.2f} | {cpu:.2f} | {our_s:.2f} | {our_c:.2f} "
                f"| {secs / our_s:.1f} | {cpu / our_c:.1f} | {diff:.1e} |",
                flush=True,
            )


if __name__ == "__main__":
    main()
