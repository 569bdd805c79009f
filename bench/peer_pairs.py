#!/usr/bin/env python3
"""Pairwise matching benchmark: cycomatch's Algorithm 1 and ZoomOut against pyFM's ZoomOut.

Every method starts from the SAME initial map (cycomatch's SHOT map, written once per pair with
`--refiner none --out`) and every map, pyFM's included, is scored by the SAME evaluator
(`cycomatch match --init-map MAP --refiner none`), so the only thing that differs between rows
is the refinement.

Usage (from the repository root, after `cargo build --release`):

    PY=$(bench/venv.sh)
    "$PY" bench/peer_pairs.py --dataset faust_r --max-pairs 20 --select spread --csv /tmp/faust_r.csv

Prints a markdown table (mean over pairs per method) and writes one CSV row per (pair, method).
See bench/README.md.
"""

import argparse
import csv
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
DATASETS = {"faust_r": "FAUST_r", "tosca_r": "TOSCA_r"}
METHODS = ("shot_init", "algorithm1", "cycomatch_zoomout", "pyfm_zoomout")
LABELS = {
    "shot_init": "initial SHOT map (no refinement)",
    "algorithm1": "cycomatch Algorithm 1",
    "cycomatch_zoomout": "cycomatch ZoomOut",
    "pyfm_zoomout": "pyFM ZoomOut",
}


def parse_args():
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--dataset", choices=sorted(DATASETS), required=True)
    p.add_argument("--data", type=Path, default=ROOT.parent / "shared" / "data",
                   help="folder holding FAUST_r/ and TOSCA_r/ (default: ../shared/data)")
    p.add_argument("--max-pairs", type=int, default=None, help="use at most N pairs of test_pairs.txt")
    p.add_argument("--select", choices=("first", "spread"), default="first",
                   help="first: the first N pairs of the list; spread: N pairs evenly spaced over the "
                        "list (index i*len//N), which mixes categories / subjects")
    p.add_argument("--bin", type=Path, default=ROOT / "target" / "release" / "cycomatch")
    p.add_argument("--cache", type=Path, default=None,
                   help="cycomatch cache folder (default: /tmp/cycomatch-peer-cache-<dataset>); per-shape "
                        "stages are computed once per shape. Reusing it across runs makes the refinement "
                        "itself a cache hit: its time is then reported as missing")
    p.add_argument("--csv", type=Path, default=None, help="per-pair CSV (default: /tmp/peer_pairs_<dataset>.csv)")
    p.add_argument("--work", type=Path, default=None, help="folder for the map files (default: a temp dir)")
    p.add_argument("--k-start", type=int, default=20, help="ZoomOut start dimension (both tools)")
    p.add_argument("--k-end", type=int, default=100, help="ZoomOut final dimension (both tools)")
    p.add_argument("--step", type=int, default=1, help="ZoomOut step (both tools)")
    p.add_argument("--pyfm-intrinsic", action="store_true",
                   help="pyFM eigenbasis on an intrinsic triangulation (default: pyFM's plain cotan)")
    p.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                   help="extra cycomatch parameter for every call (e.g. eigenbasis.k=300)")
    return p.parse_args()


def read_pairs(folder: Path, max_pairs, select):
    pairs = [line.split() for line in (folder / "test_pairs.txt").read_text().splitlines() if line.strip()]
    if max_pairs is None or max_pairs >= len(pairs):
        return list(range(len(pairs))), pairs
    if select == "first":
        idx = list(range(max_pairs))
    else:
        idx = [i * len(pairs) // max_pairs for i in range(max_pairs)]
    return idx, [pairs[i] for i in idx]


def read_off(path: Path):
    """ASCII OFF with 0-based triangles (the data README's format)."""
    tokens = path.read_text().split()
    if not tokens or tokens[0] != "OFF":
        raise ValueError(f"{path}: not an ASCII OFF file")
    nv, nf = int(tokens[1]), int(tokens[2])
    v = np.array(tokens[4:4 + 3 * nv], dtype=np.float64).reshape(nv, 3)
    f = np.array(tokens[4 + 3 * nv:4 + 3 * nv + 4 * nf], dtype=np.int64).reshape(nf, 4)
    if not np.all(f[:, 0] == 3):
        raise ValueError(f"{path}: only triangles are supported")
    return v, f[:, 1:]


def read_map(path: Path):
    lines = [l for l in path.read_text().splitlines() if l.strip() and not l.startswith("#")]
    return np.array([int(l) for l in lines], dtype=np.int64)


class Cycomatch:
    def __init__(self, binary: Path, cache: Path, folder: Path, extra_sets):
        self.binary, self.cache, self.folder, self.extra = binary, cache, folder, extra_sets

    def match(self, a, b, *args):
        off, corres = self.folder / "off", self.folder / "corres"
        cmd = [str(self.binary), "match", str(off / f"{a}.off"), str(off / f"{b}.off"),
               "--gt-vts", str(corres / f"{a}.vts"), str(corres / f"{b}.vts"),
               "--gt-sym-vts", str(corres / f"{b}.sym.vts"),
               "--json", "--cache", str(self.cache), *args]
        for s in self.extra:
            cmd += ["--set", s]
        t0 = time.perf_counter()
        out = subprocess.run(cmd, capture_output=True, text=True)
        wall = time.perf_counter() - t0
        if out.returncode != 0:
            sys.exit(f"cycomatch failed ({out.returncode}): {' '.join(cmd)}\n{out.stderr}")
        report = json.loads(out.stdout)
        report["_wall"] = wall
        return report


def stage_seconds(report, stage):
    """Compute seconds of `stage` in this call, or None when it was a cache hit (not measured here)."""
    st = report.get("stages", {}).get(stage)
    if not st or st.get("computed", 0) == 0:
        return None
    return st["compute_seconds"]


class PyFM:
    """pyFM's TriMesh + ZoomOut, eigenbases computed once per shape and kept in memory."""

    def __init__(self, folder: Path, k_eig: int, intrinsic: bool):
        from pyFM.mesh import TriMesh  # noqa: F401  (import errors surface early)
        self.folder, self.k_eig, self.intrinsic = folder, k_eig, intrinsic
        self.meshes, self.eig_seconds = {}, {}

    def mesh(self, name):
        if name not in self.meshes:
            from pyFM.mesh import TriMesh
            v, f = read_off(self.folder / "off" / f"{name}.off")
            m = TriMesh(v, f, name=name)
            t0 = time.perf_counter()
            m.process(k=self.k_eig, intrinsic=self.intrinsic)
            self.eig_seconds[name] = time.perf_counter() - t0
            self.meshes[name] = m
        return self.meshes[name]

    def zoomout(self, a, b, init_ab, k_start, k_end, step):
        """Map A -> B. pyFM's FM_12 is (k2, k1) and maps functions on mesh1 to mesh2, and its
        p2p_21 gives a mesh1 vertex per mesh2 vertex, so our A -> B map is p2p_21 with
        mesh1 = B, mesh2 = A."""
        from pyFM.refine.zoomout import mesh_zoomout_refine_p2p
        mesh1, mesh2 = self.mesh(b), self.mesh(a)
        if len(init_ab) != mesh2.n_vertices:
            raise ValueError(f"initial map has {len(init_ab)} entries, {a} has {mesh2.n_vertices} vertices")
        nit = (k_end - k_start) // step
        t0 = time.perf_counter()
        _, p2p_21 = mesh_zoomout_refine_p2p(init_ab, mesh1, mesh2, k_init=k_start, nit=nit, step=step,
                                            return_p2p=True)
        return np.asarray(p2p_21), time.perf_counter() - t0


def fmt(x, digits=4):
    return "n/a" if x is None or (isinstance(x, float) and np.isnan(x)) else f"{x:.{digits}f}"


def mean(xs):
    xs = [x for x in xs if x is not None]
    return float(np.mean(xs)) if xs else None


def main():
    args = parse_args()
    if (args.k_end - args.k_start) % args.step:
        sys.exit("--k-end - --k-start must be a multiple of --step (pyFM takes an iteration count)")
    folder = args.data / DATASETS[args.dataset]
    if not folder.is_dir():
        sys.exit(f"{folder} not found (give --data)")
    if not args.bin.is_file():
        sys.exit(f"{args.bin} not found: run `cargo build --release` first (or give --bin)")
    cache = args.cache or Path(f"/tmp/cycomatch-peer-cache-{args.dataset}")
    csv_path = args.csv or Path(f"/tmp/peer_pairs_{args.dataset}.csv")
    work = args.work or Path(tempfile.mkdtemp(prefix=f"peer_pairs_{args.dataset}_"))
    work.mkdir(parents=True, exist_ok=True)

    idx, pairs = read_pairs(folder, args.max_pairs, args.select)
    zo_sets = [f"zoomout.k_start={args.k_start}", f"zoomout.k_end={args.k_end}", f"zoomout.step={args.step}"]
    cy = Cycomatch(args.bin, cache, folder, args.set)
    pyfm = PyFM(folder, args.k_end, args.pyfm_intrinsic)
    rows = []
    prep = {"eigenbasis": 0.0, "geodesics": 0.0, "shot": 0.0}
    t_start = time.perf_counter()
    print(f"{args.dataset}: {len(pairs)} pairs (list indices {idx}), cache {cache}, maps in {work}",
          file=sys.stderr)
    for n, (i, (a, b)) in enumerate(zip(idx, pairs)):
        init_path = work / f"{a}__{b}.shot.txt"
        r0 = cy.match(a, b, "--refiner", "none", "--out", str(init_path))
        for s in prep:
            prep[s] += stage_seconds(r0, s) or 0.0
        r1 = cy.match(a, b, "--refiner", "algorithm1")
        r2 = cy.match(a, b, "--refiner", "zoomout", *sum((["--set", s] for s in zo_sets), []))
        init_ab = read_map(init_path)
        p2p, zo_s = pyfm.zoomout(a, b, init_ab, args.k_start, args.k_end, args.step)
        pyfm_path = work / f"{a}__{b}.pyfm.txt"
        np.savetxt(pyfm_path, p2p, fmt="%d")
        r3 = cy.match(a, b, "--init-map", str(pyfm_path), "--refiner", "none")
        results = {
            "shot_init": (r0, stage_seconds(r0, "initial_map")),
            "algorithm1": (r1, stage_seconds(r1, "algorithm1")),
            "cycomatch_zoomout": (r2, stage_seconds(r2, "zoomout")),
            "pyfm_zoomout": (r3, zo_s),
        }
        for method, (r, secs) in results.items():
            rows.append({
                "list_index": i, "source": a, "target": b, "method": method,
                "mean_error_diameter": r["mean_error_diameter"],
                "mean_error_sqrt_area": r["mean_error_sqrt_area"],
                "flip_rate": r.get("flip_rate"),
                "initial_mean_error_diameter": r0["mean_error_diameter"],
                "seconds": secs,
            })
        print(f"[{n + 1}/{len(pairs)}] {a} -> {b}: init {r0['mean_error_diameter']:.4f}  "
              f"alg1 {r1['mean_error_diameter']:.4f} ({fmt(results['algorithm1'][1], 1)} s)  "
              f"cy-zo {r2['mean_error_diameter']:.4f} ({fmt(results['cycomatch_zoomout'][1], 1)} s)  "
              f"pyfm-zo {r3['mean_error_diameter']:.4f} ({zo_s:.1f} s)  "
              f"[{time.perf_counter() - t_start:.0f} s elapsed]", file=sys.stderr, flush=True)

    csv_path.parent.mkdir(parents=True, exist_ok=True)
    with csv_path.open("w", newline="") as fh:
        w = csv.DictWriter(fh, fieldnames=list(rows[0]))
        w.writeheader()
        w.writerows(rows)

    print(f"\n{args.dataset}, {len(pairs)} pairs ({args.select}; test_pairs.txt line indices, 0-based: "
          f"{idx}); ZoomOut k {args.k_start}->{args.k_end} step {args.step}"
          + (f"; cycomatch --set {' '.join(args.set)}" if args.set else "") + "\n")
    print("| method | mean err / diameter | median err / diameter | mean err / sqrt(area) | flip rate | "
          "refinement s / pair | pairs better than pyFM ZoomOut |")
    print("|---|---|---|---|---|---|---|")
    pyfm_err = {(r["source"], r["target"]): r["mean_error_diameter"] for r in rows if r["method"] == "pyfm_zoomout"}
    for m in METHODS:
        mr = [r for r in rows if r["method"] == m]
        better = sum(r["mean_error_diameter"] < pyfm_err[(r["source"], r["target"])] for r in mr)
        print(f"| {LABELS[m]} | {fmt(mean(r['mean_error_diameter'] for r in mr))} | "
              f"{fmt(float(np.median([r['mean_error_diameter'] for r in mr])))} | "
              f"{fmt(mean(r['mean_error_sqrt_area'] for r in mr))} | {fmt(mean(r['flip_rate'] for r in mr), 3)} | "
              f"{fmt(mean(r['seconds'] for r in mr), 2)} | "
              f"{'-' if m == 'pyfm_zoomout' else f'{better}/{len(mr)}'} |")
    n_shapes = len(pyfm.eig_seconds)
    print(f"\nPer-shape preprocessing (computed in this run, summed): cycomatch eigenbasis "
          f"{prep['eigenbasis']:.1f} s, geodesics {prep['geodesics']:.1f} s, SHOT {prep['shot']:.1f} s; "
          f"pyFM eigenbasis (k={args.k_end}, {'intrinsic' if args.pyfm_intrinsic else 'cotan'}) "
          f"{sum(pyfm.eig_seconds.values()):.1f} s for {n_shapes} shapes "
          f"({sum(pyfm.eig_seconds.values()) / max(n_shapes, 1):.2f} s / shape). "
          f"Wall {time.perf_counter() - t_start:.0f} s. Per-pair CSV: {csv_path}")


if __name__ == "__main__":
    main()
