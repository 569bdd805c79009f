#!/usr/bin/env python3
"""Pairwise peer benchmark "as its users run it": pyFM's own standard pipeline against cycomatch.

Unlike bench/peer_pairs.py (which starts pyFM's ZoomOut from cycomatch's SHOT map), pyFM here
runs its standard pipeline from its own inputs, per pair of test_pairs.txt:

    TriMesh.load(off, area_normalize=True, center=True)       (both meshes, fresh per pair)
    FunctionalMapping(mesh1, mesh2)
    .preprocess(n_descr=100, descr_type='WKS', subsample_step=5)   (k_process = 200 eigenpairs)
    .fit(K=(30, 30), w_descr=1, w_lap=1e-1, w_dcomm=1, w_orient=1)
    .zoomout_refine(nit=16, step=5)                           (k 30 -> 110, all vertices)
    .get_p2p(FM_zo)

pyFM's point map p2p_21 gives a vertex of mesh1 for each vertex of mesh2, so for our edge
A -> B (one vertex of B per vertex of A) pyFM is run with mesh1 = B and mesh2 = A.

cycomatch runs `cycomatch match A B` with each `--ours LABEL=ARGS` configuration (default: just
`default=""`, i.e. SHOT + Algorithm 1). Every map, pyFM's and ours, is then scored by ONE
evaluator: `cycomatch match A B --init-map MAP --refiner none --gt-vts ... --gt-sym-vts ... --json`.

Usage (from the repository root, after `cargo build --release`):

    PY=$(bench/venv.sh)
    "$PY" bench/peer_standard.py --dataset faust_r --max-pairs 40 --select spread \\
        --cache /work/results/cache-faust_r --pyfm-maps /work/results/pyfm-maps-faust_r \\
        --csv /work/results/standard_faust_r.csv

stdout: a header line with the pyFM settings and a markdown table; stderr: one line per pair.
See bench/README.md.
"""

import os

for _v in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_v, "1")  # before numpy is imported (the box has 2 shared cores)

import argparse
import csv
import json
import resource
import shlex
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from peer_pairs import DATASETS, Cycomatch, read_map, read_pairs

ROOT = Path(__file__).resolve().parent.parent

# pyFM's standard pipeline (its README quickstart and matching example), as keyword arguments
# of the installed pyfmaps API (1.3: the spectrum size K moved from preprocess() to fit()).
PYFM_SETTINGS = {
    "load": {"area_normalize": True, "center": True},
    "preprocess": {"n_descr": 100, "descr_type": "WKS", "subsample_step": 5, "k_process": 200},
    "fit": {"K": (30, 30), "w_descr": 1.0, "w_lap": 1e-1, "w_dcomm": 1.0, "w_orient": 1.0},
    "zoomout": {"nit": 16, "step": 5},
}
PER_SHAPE_STAGES = ("eigenbasis", "geodesics", "shot")
NOT_TIMED_STAGES = ("given_map",)


def pyfm_version():
    try:
        from importlib.metadata import version
        return version("pyfmaps")
    except Exception:  # noqa: BLE001
        return "?"


def settings_line():
    s = PYFM_SETTINGS
    return (f"pyFM {pyfm_version()} standard pipeline: TriMesh.load(area_normalize=True, center=True); "
            f"preprocess({', '.join(f'{k}={v!r}' for k, v in s['preprocess'].items())}); "
            f"fit({', '.join(f'{k}={v!r}' for k, v in s['fit'].items())}); "
            f"zoomout_refine({', '.join(f'{k}={v!r}' for k, v in s['zoomout'].items())}) "
            f"(k {s['fit']['K'][0]} -> {s['fit']['K'][0] + s['zoomout']['nit'] * s['zoomout']['step']}, "
            f"all vertices); get_p2p(FM_zo)")


class Clock:
    """CPU (time.process_time: every thread of this process) and wall seconds of a block."""

    def __enter__(self):
        self.c0, self.w0 = time.process_time(), time.perf_counter()
        return self

    def __exit__(self, *exc):
        self.cpu, self.wall = time.process_time() - self.c0, time.perf_counter() - self.w0


def pyfm_load(path: Path):
    from pyFM.mesh import TriMesh
    return TriMesh.load(str(path), **PYFM_SETTINGS["load"])


def pyfm_process(mesh):
    """The eigendecomposition preprocess() would do; done beforehand, preprocess() reuses it."""
    mesh.process(k=PYFM_SETTINGS["preprocess"]["k_process"], verbose=False)
    return mesh


def pyfm_match(mesh_a, mesh_b):
    """pyFM's standard pipeline for our edge A -> B (one vertex of B per vertex of A).

    pyFM maps functions mesh1 -> mesh2 and points mesh2 -> mesh1, so mesh1 = B, mesh2 = A.
    Meshes whose spectrum is already computed (pyfm_process) are not decomposed again.
    Returns the map (n_A,), pyFM's refined functional map FM_12 (B -> A functions) and the CPU /
    wall seconds of preprocess (eigenpairs unless already there, and descriptors), fit and
    ZoomOut (with the final point map)."""
    from pyFM.functional import FunctionalMapping
    s = PYFM_SETTINGS
    model = FunctionalMapping(mesh_b, mesh_a)
    with Clock() as c_pre:
        model.preprocess(**s["preprocess"], verbose=False)
    with Clock() as c_fit:
        model.fit(**s["fit"], verbose=False)
    with Clock() as c_zo:
        fm_zo = model.zoomout_refine(**s["zoomout"], verbose=False)
        p2p_21 = np.asarray(model.get_p2p(fm_zo))
    if len(p2p_21) != mesh_a.n_vertices:
        raise AssertionError(f"pyFM map has {len(p2p_21)} entries, the source has {mesh_a.n_vertices} vertices")
    secs = {"preprocess_cpu": c_pre.cpu, "preprocess_wall": c_pre.wall, "fit_cpu": c_fit.cpu,
            "fit_wall": c_fit.wall, "zoomout_cpu": c_zo.cpu, "zoomout_wall": c_zo.wall}
    return p2p_21, fm_zo, secs


def pyfm_pair(folder: Path, a: str, b: str):
    """The whole standard pipeline for one pair, as a user runs it: both meshes loaded and
    decomposed in the timed section."""
    with Clock() as c_load:
        mesh_a, mesh_b = pyfm_load(folder / "off" / f"{a}.off"), pyfm_load(folder / "off" / f"{b}.off")
    p2p, _, secs = pyfm_match(mesh_a, mesh_b)
    secs["preprocess_cpu"] += c_load.cpu
    secs["preprocess_wall"] += c_load.wall
    secs["cpu"] = secs["preprocess_cpu"] + secs["fit_cpu"] + secs["zoomout_cpu"]
    secs["wall"] = secs["preprocess_wall"] + secs["fit_wall"] + secs["zoomout_wall"]
    return p2p, secs


def settings_key():
    return json.dumps({"pyfmaps": pyfm_version(), **PYFM_SETTINGS}, sort_keys=True, default=list)


def pyfm_cached(maps_dir, folder, a, b):
    """pyFM's map and timings for A -> B, from maps_dir when an earlier run with the same
    settings left them there (then `reused` is True), computed (and kept there) otherwise."""
    if maps_dir is not None:
        mp, meta = maps_dir / f"{a}__{b}.pyfm.txt", maps_dir / f"{a}__{b}.pyfm.json"
        if mp.is_file() and meta.is_file():
            info = json.loads(meta.read_text())
            if info.get("settings") == settings_key():
                return read_map(mp), info["seconds"], True
    p2p, secs = pyfm_pair(folder, a, b)
    if maps_dir is not None:
        maps_dir.mkdir(parents=True, exist_ok=True)
        np.savetxt(mp, p2p, fmt="%d", header=f"pyFM standard pipeline map {a} -> {b} (0-based)")
        meta.write_text(json.dumps({"settings": settings_key(), "seconds": secs}, indent=1))
    return p2p, secs, False


def child_cpu():
    r = resource.getrusage(resource.RUSAGE_CHILDREN)
    return r.ru_utime + r.ru_stime


def stage_split(report):
    """(per-edge, per-shape) compute seconds of the stages this call computed; None where none."""
    edge = shape = None
    for name, st in report.get("stages", {}).items():
        if st.get("computed", 0) == 0 or name in NOT_TIMED_STAGES:
            continue
        if name in PER_SHAPE_STAGES:
            shape = (shape or 0.0) + st["compute_seconds"]
        else:
            edge = (edge or 0.0) + st["compute_seconds"]
    return edge, shape


def parse_ours(specs):
    out = []
    for spec in specs:
        label, sep, extra = spec.partition("=")
        if not sep or not label or not label.replace("_", "").replace("-", "").replace("+", "").isalnum():
            sys.exit(f"--ours {spec!r}: expected LABEL=ARGS with a simple label (letters, digits, _ - +)")
        if label == "pyfm" or any(label == l for l, _ in out):
            sys.exit(f"--ours {spec!r}: the label must be unique and not 'pyfm'")
        out.append((label, shlex.split(extra)))
    return out


def parse_args():
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--dataset", choices=sorted(DATASETS), required=True)
    p.add_argument("--data", type=Path, default=ROOT.parent / "shared" / "data",
                   help="folder holding FAUST_r/ and TOSCA_r/ (default: ../shared/data)")
    p.add_argument("--max-pairs", type=int, default=None, help="use at most N pairs of test_pairs.txt")
    p.add_argument("--select", choices=("first", "spread"), default="first",
                   help="first: the first N pairs; spread: N pairs evenly spaced over the list (as peer_pairs.py)")
    p.add_argument("--bin", type=Path, default=ROOT / "target" / "release" / "cycomatch")
    p.add_argument("--ours", action="append", default=None, metavar="LABEL=ARGS",
                   help="a cycomatch configuration: extra `cycomatch match` arguments, e.g. "
                        "'fit+a1=--init descriptor-fit' (repeatable; default: default=\"\")")
    p.add_argument("--cache", type=Path, default=None,
                   help="cycomatch cache (default /tmp/cycomatch-peer-cache-<dataset>); per-edge stages "
                        "found there are cache hits, reported as n/a")
    p.add_argument("--pyfm-maps", type=Path, default=None,
                   help="keep pyFM's maps and timings here; a rerun reuses those present")
    p.add_argument("--csv", type=Path, default=None, help="per (pair, method) CSV (default /tmp/peer_standard_<dataset>.csv)")
    p.add_argument("--work", type=Path, default=None, help="folder for our map files (default: a temp dir)")
    p.add_argument("--table-only", action="store_true",
                   help="run nothing: print the table of an earlier run from its --csv (same --dataset, "
                        "--max-pairs, --select, --ours)")
    return p.parse_args()


def read_rows(csv_path: Path):
    """The rows of an earlier run's CSV, with numbers and booleans back."""
    def conv(k, v):
        if v == "":
            return None
        if k in ("source", "target", "method"):
            return v
        if k == "pyfm_reused":
            return v == "True"
        return int(v) if k == "list_index" else float(v)
    with csv_path.open() as fh:
        return [{k: conv(k, v) for k, v in r.items()} for r in csv.DictReader(fh)]


def fmt(x, digits=4):
    return "n/a" if x is None or (isinstance(x, float) and np.isnan(x)) else f"{x:.{digits}f}"


def mean(xs):
    xs = [x for x in xs if x is not None]
    return float(np.mean(xs)) if xs else None


def main():
    args = parse_args()
    folder = args.data / DATASETS[args.dataset]
    if not folder.is_dir():
        sys.exit(f"{folder} not found (give --data)")
    if not args.bin.is_file():
        sys.exit(f"{args.bin} not found: run `cargo build --release` first (or give --bin)")
    ours = parse_ours(args.ours if args.ours is not None else ['default='])
    cache = args.cache or Path(f"/tmp/cycomatch-peer-cache-{args.dataset}")
    csv_path = args.csv or Path(f"/tmp/peer_standard_{args.dataset}.csv")
    work = args.work or Path(tempfile.mkdtemp(prefix=f"peer_standard_{args.dataset}_"))
    work.mkdir(parents=True, exist_ok=True)
    idx, pairs = read_pairs(folder, args.max_pairs, args.select)
    if args.table_only:
        rows = read_rows(csv_path)
        got = sorted({(r["list_index"], r["method"]) for r in rows})
        want = sorted((i, m) for i in idx for m in ["pyfm"] + [l for l, _ in ours])
        if got != want:
            sys.exit(f"{csv_path} holds other pairs or methods than --max-pairs/--select/--ours ask for")
        print_table(args, idx, pairs, ours, rows, csv_path, None)
        return
    cy = Cycomatch(args.bin, cache, folder, [])  # no --set: ours' arguments go with each call

    def call(a, b, *argv):
        c0 = child_cpu()
        r = cy.match(a, b, *argv)
        r["_cpu"] = child_cpu() - c0
        return r

    print(f"{args.dataset}: {len(pairs)} pairs (list indices {idx}), cache {cache}, our maps in {work}, "
          f"pyFM maps in {args.pyfm_maps or '(not kept)'}\n{settings_line()}", file=sys.stderr, flush=True)
    rows, t_start = [], time.perf_counter()
    for n, (i, (a, b)) in enumerate(zip(idx, pairs)):
        base = {"list_index": i, "source": a, "target": b}
        # Ours first, so that its per-shape stages (eigenbasis, geodesics, SHOT) are computed,
        # and timed, by its own call rather than by an evaluator call.
        ours_runs = []
        for label, extra in ours:
            out = work / f"{a}__{b}.{label}.txt"
            ours_runs.append((label, out, call(a, b, "--out", str(out), *extra)))
        p2p, psecs, reused = pyfm_cached(args.pyfm_maps, folder, a, b)
        pyfm_path = work / f"{a}__{b}.pyfm.txt"
        np.savetxt(pyfm_path, p2p, fmt="%d")
        ev = call(a, b, "--init-map", str(pyfm_path), "--refiner", "none")
        rows.append({**base, "method": "pyfm", "mean_error_diameter": ev["mean_error_diameter"],
                     "mean_error_sqrt_area": ev["mean_error_sqrt_area"], "flip_rate": ev.get("flip_rate"),
                     "cpu_seconds": psecs["cpu"], "wall_seconds": psecs["wall"],
                     "edge_stage_seconds": None, "shape_stage_seconds": None,
                     "pyfm_preprocess_cpu": psecs["preprocess_cpu"], "pyfm_fit_cpu": psecs["fit_cpu"],
                     "pyfm_zoomout_cpu": psecs["zoomout_cpu"], "pyfm_reused": reused,
                     "self_reported_error": None})
        line = [f"pyfm {ev['mean_error_diameter']:.4f} ({psecs['cpu']:.1f} s cpu{', reused' if reused else ''})"]
        for label, out, r in ours_runs:
            edge_s, shape_s = stage_split(r)
            ev = call(a, b, "--init-map", str(out), "--refiner", "none")
            if abs(ev["mean_error_diameter"] - r["mean_error_diameter"]) > 1e-9:
                print(f"  note: {label} reports {r['mean_error_diameter']:.6f} itself, the evaluator "
                      f"{ev['mean_error_diameter']:.6f}", file=sys.stderr)
            rows.append({**base, "method": label, "mean_error_diameter": ev["mean_error_diameter"],
                         "mean_error_sqrt_area": ev["mean_error_sqrt_area"], "flip_rate": ev.get("flip_rate"),
                         "cpu_seconds": r["_cpu"], "wall_seconds": r["_wall"],
                         "edge_stage_seconds": edge_s, "shape_stage_seconds": shape_s,
                         "pyfm_preprocess_cpu": None, "pyfm_fit_cpu": None, "pyfm_zoomout_cpu": None,
                         "pyfm_reused": None, "self_reported_error": r["mean_error_diameter"]})
            line.append(f"{label} {ev['mean_error_diameter']:.4f} (edge {fmt(edge_s, 1)}, "
                        f"shape {fmt(shape_s, 1)}, {r['_cpu']:.1f} s cpu)")
        print(f"[{n + 1}/{len(pairs)}] {a} -> {b}: " + "  ".join(line)
              + f"  [{time.perf_counter() - t_start:.0f} s]", file=sys.stderr, flush=True)

    csv_path.parent.mkdir(parents=True, exist_ok=True)
    with csv_path.open("w", newline="") as fh:
        w = csv.DictWriter(fh, fieldnames=list(rows[0]))
        w.writeheader()
        w.writerows(rows)

    print_table(args, idx, pairs, ours, rows, csv_path, time.perf_counter() - t_start)


def print_table(args, idx, pairs, ours, rows, csv_path, wall):
    by = {m: [r for r in rows if r["method"] == m] for m in ["pyfm"] + [l for l, _ in ours]}
    pyfm_err = {(r["source"], r["target"]): r["mean_error_diameter"] for r in by["pyfm"]}
    pyfm_mean = mean(pyfm_err.values())
    reused = sum(bool(r["pyfm_reused"]) for r in by["pyfm"])
    print(f"\n### {args.dataset}: pyFM's standard pipeline vs cycomatch, {len(pairs)} pairs of test_pairs.txt "
          f"({args.select}; 0-based line indices {idx})\n")
    print(settings_line() + ".  ")
    print("cycomatch: " + ", ".join(f"`{l}` = `cycomatch match A B{' ' + ' '.join(e) if e else ''}`"
                                    for l, e in ours)
          + ". One evaluator for every map: `cycomatch match A B --init-map MAP --refiner none "
            "--gt-vts A.vts B.vts --gt-sym-vts B.sym.vts --json` (error = mean geodesic error / B's "
            "geodesic diameter over the ground-truth points).\n")
    print("| method | mean err | median err | max err | mean err / √area | flip rate | mean / pyFM mean | "
          "pairs > 0.01 worse than pyFM | worst pair vs pyFM (difference) | CPU s / pair | per-edge s / pair (pyFM: CPU; ours: stage elapsed) |")
    print("|---|---|---|---|---|---|---|---|---|---|---|")
    for m, mr in by.items():
        errs = [r["mean_error_diameter"] for r in mr]
        if m == "pyfm":
            label, cmp = f"pyFM {pyfm_version()} standard", "1 | – | –"
            edge = mean(r["pyfm_fit_cpu"] + r["pyfm_zoomout_cpu"] for r in mr)
            cpu = mean(r["cpu_seconds"] for r in mr)
        else:
            label = f"cycomatch `{m}`"
            edge = mean(r["edge_stage_seconds"] for r in mr)
            # calls that were complete cache hits computed nothing: not timings
            cpu = mean(r["cpu_seconds"] for r in mr if r["edge_stage_seconds"] is not None)
            diffs = [(r["mean_error_diameter"] - pyfm_err[(r["source"], r["target"])], r) for r in mr]
            worse = sum(d > 0.01 for d, _ in diffs)
            d, wr = max(diffs, key=lambda x: x[0])
            cmp = (f"{mean(errs) / pyfm_mean:.3f} | {worse}/{len(mr)} | "
                   f"{wr['source']} → {wr['target']} ({d:+.4f})")
        print(f"| {label} | {fmt(mean(errs))} | {fmt(float(np.median(errs)))} | {fmt(max(errs))} | "
              f"{fmt(mean(r['mean_error_sqrt_area'] for r in mr))} | {fmt(mean(r['flip_rate'] for r in mr), 3)} | "
              f"{cmp} | {fmt(cpu, 2)} | {fmt(edge, 2)} |")
    pr = by["pyfm"]
    print(f"\nTimes. pyFM: CPU s per pair = time.process_time (all threads of this process) of the whole "
          f"pipeline from the two OFF files, as a user pays it: preprocess (load + "
          f"{PYFM_SETTINGS['preprocess']['k_process']} eigenpairs of both meshes + WKS) "
          f"{fmt(mean(r['pyfm_preprocess_cpu'] for r in pr), 2)}, fit {fmt(mean(r['pyfm_fit_cpu'] for r in pr), 2)}, "
          f"ZoomOut {fmt(mean(r['pyfm_zoomout_cpu'] for r in pr), 2)} (per-edge s = fit + ZoomOut); wall "
          f"{fmt(mean(r['wall_seconds'] for r in pr), 2)} s per pair"
          + (f"; {reused} of {len(pr)} pairs' maps and times reused from --pyfm-maps" if reused else "") + ".  ")
    for m, mr in by.items():
        if m == "pyfm":
            continue
        n_edge = sum(r["edge_stage_seconds"] is not None for r in mr)
        shapes = [r["shape_stage_seconds"] for r in mr if r["shape_stage_seconds"] is not None]
        edge_only = [r["cpu_seconds"] for r in mr
                     if r["edge_stage_seconds"] is not None and r["shape_stage_seconds"] is None]
        print(f"cycomatch `{m}`: CPU s per pair = user+sys of the `cycomatch match` process (mean over the "
              f"calls that computed their edge), which includes "
              f"the per-shape stages (eigenbasis, geodesics, SHOT) only where a shape was not yet in the cache "
              f"(this run computed them in {len(shapes)} of {len(mr)} calls, {sum(shapes):.1f} s of stage time "
              f"in all); per-edge s = the per-edge stages' own compute seconds (initial map + refinement, elapsed "
              f"time) from `--json`, mean over the {n_edge} of {len(mr)} pairs computed in this run (the others "
              f"were cache hits); wall {fmt(mean(r['wall_seconds'] for r in mr), 2)} s per call. Calls that "
              f"computed the per-edge stages only (both shapes already cached), the cost comparable with "
              f"pyFM's fit + ZoomOut: {fmt(mean(edge_only), 2)} s CPU per pair over {len(edge_only)} calls.  ")
    print((f"Run wall {wall:.0f} s. " if wall is not None else "") + f"Per-pair CSV: {csv_path}")


if __name__ == "__main__":
    main()
