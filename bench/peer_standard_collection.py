#!/usr/bin/env python3
"""Collection peer benchmark "as its users run it": pyFM's standard pipeline + its Consistent
ZoomOut against the whole cycomatch pipeline, on one collection, one evaluator.

On one collection (a FAUST_r subject, `--glob 'tr_reg_01?'`, or a TOSCA_r category,
`--dataset tosca_r --glob 'dog*'`), complete directed graph:

  pyFM pairwise: the standard pipeline of bench/peer_standard.py (pyfm_match) on every directed
      edge, each mesh loaded (area_normalize, center) and decomposed (200 eigenpairs) once;
  pyFM CZO:   pyFM.FMN.FMN built from the meshes and functional maps of size --czo-k-init
      converted from THOSE pairwise point maps, then FMN.zoomout_refine with the settings of
      pyFM's example notebook (examples/functional_map_network/FMN_base.ipynb);
  ours:       `cycomatch run PIPELINE` cold (a fresh cache), whose pairwise (Algorithm 1) and
      refined (consistency) maps it evaluates itself.

Every map is scored by `cycomatch eval PIPELINE --external pyfm_pairwise=DIR
--external pyfm_czo=DIR --json` (mean geodesic error / diameter and / sqrt(area), flip rate,
cycle error over every directed 3-cycle). Times are CPU seconds of the whole pipeline: pyFM's in
this process (time.process_time: loading, eigendecompositions, all descriptors, fits, ZoomOuts,
and the CZO), ours the cold `cycomatch run` child's user+sys (resource.getrusage).

Usage (from the repository root, after `cargo build --release`):
  PY=$(bench/venv.sh)
  "$PY" bench/peer_standard_collection.py --dataset faust_r --glob 'tr_reg_01?' \\
      --pyfm-maps /work/results/pyfm-collection-faust_r_01
"""

import os

for _v in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_v, "1")

import argparse
import contextlib
import fnmatch
import json
import resource
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from peer_pairs import read_map
from peer_standard import (Clock, pyfm_load, pyfm_match, pyfm_process, pyfm_version, settings_key,
                           settings_line)

ROOT = Path(__file__).resolve().parent.parent
DATASETS = {"faust_r": ("FAUST_r", "pipelines/faust_r_subject.toml", "tr_reg_00?"),
            "tosca_r": ("TOSCA_r", "pipelines/tosca_r.toml", "cat*")}


def parse_args():
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--dataset", choices=sorted(DATASETS), default="faust_r")
    p.add_argument("--glob", default=None, help="collection filter (default: tr_reg_00? / cat*)")
    p.add_argument("--data", type=Path, default=ROOT.parent / "shared" / "data")
    p.add_argument("--bin", type=Path, default=ROOT / "target" / "release" / "cycomatch")
    p.add_argument("--work", type=Path, default=None, help="folder for the cache, maps and eval files (default: temporary)")
    p.add_argument("--keep-cache", action="store_true", help="keep the fresh cycomatch cache (default: deleted at the end)")
    p.add_argument("--cache", type=Path, default=None,
                   help="run cycomatch on this existing store instead of a fresh one (kept; the run is then "
                        "not cold and its times are labelled warm): for accuracy tables whose shapes are cached")
    p.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                   help="extra cycomatch pipeline parameter (e.g. consistent_zoomout.enabled=true)")
    p.add_argument("--pyfm-maps", type=Path, default=None,
                   help="keep pyFM's maps and times here; a rerun with the same settings reuses them")
    # pyFM's FMN_base.ipynb: K = 30 initial maps, zoomout_refine(nit=10, step=5, subsample=3000,
    # isometric=True, weight_type='icsm', M_init=None, cclb_ratio=.9, n_jobs=1, equals_id=False)
    p.add_argument("--czo-k-init", type=int, default=30, help="size of the functional maps CZO starts from")
    p.add_argument("--czo-nit", type=int, default=10)
    p.add_argument("--czo-step", type=int, default=5)
    p.add_argument("--czo-subsample", type=int, default=3000)
    p.add_argument("--markdown", type=Path, default=None, help="also write the table to this file")
    return p.parse_args()


def czo_settings(args):
    return {"K": args.czo_k_init, "nit": args.czo_nit, "step": args.czo_step, "subsample": args.czo_subsample,
            "isometric": True, "weight_type": "icsm", "M_init": None, "cclb_ratio": 0.9, "n_jobs": 1,
            "equals_id": False}


def child_cpu():
    r = resource.getrusage(resource.RUSAGE_CHILDREN)
    return r.ru_utime + r.ru_stime


def cycomatch(args, pipeline, glob, cache, *argv):
    cmd = [str(args.bin), *argv, str(ROOT / pipeline),
           "--set", f"collection.glob={glob}", "--set", f"collection.dir={args.data / DATASETS[args.dataset][0]}"]
    for s in args.set:
        cmd += ["--set", s]
    env = dict(os.environ, CYCOMATCH_CACHE=str(cache))
    c0, t0 = child_cpu(), time.perf_counter()
    out = subprocess.run(cmd, capture_output=True, text=True, env=env)
    cpu, wall = child_cpu() - c0, time.perf_counter() - t0
    if out.returncode != 0:
        sys.exit(f"cycomatch failed ({out.returncode}): {' '.join(cmd)}\n{out.stderr}")
    return json.loads(out.stdout), cpu, wall


def write_maps(folder: Path, names, maps):
    folder.mkdir(parents=True, exist_ok=True)
    for (a, b), m in maps.items():
        np.savetxt(folder / f"{names[a]}-to-{names[b]}.map.txt", m, fmt="%d",
                   header=f"point map {names[a]} -> {names[b]} (0-based), pyFM peer benchmark")


def read_maps(folder: Path, names, edges):
    return {(a, b): read_map(folder / f"{names[a]}-to-{names[b]}.map.txt") for a, b in edges}


def run_pyfm(args, folder, names, edges):
    """pyFM's pairwise standard pipeline on every edge, then its Consistent ZoomOut from those
    maps. Returns (pairwise maps, CZO maps, times)."""
    from pyFM.FMN import FMN
    from pyFM.spectral import mesh_p2p_to_FM
    cz = czo_settings(args)
    times = {}
    with Clock() as c:
        meshes = [pyfm_process(pyfm_load(folder / "off" / f"{n}.off")) for n in names]
    times["load_eig_cpu"], times["load_eig_wall"] = c.cpu, c.wall
    pairwise, per_edge = {}, {"preprocess_cpu": 0.0, "fit_cpu": 0.0, "zoomout_cpu": 0.0}
    with Clock() as c:
        for n, (a, b) in enumerate(edges):
            pairwise[(a, b)], _, secs = pyfm_match(meshes[a], meshes[b])
            for k in per_edge:
                per_edge[k] += secs[k]
            if (n + 1) % 10 == 0 or n + 1 == len(edges):
                print(f"  pyFM pairwise {n + 1}/{len(edges)} edges [{time.perf_counter() - c.w0:.0f} s]",
                      file=sys.stderr, flush=True)
    times["pairwise_cpu"], times["pairwise_wall"] = c.cpu, c.wall
    times.update({f"pairwise_{k}": v for k, v in per_edge.items()})

    # FMN keys an edge (i, j) by FM_ij (functions of mesh i -> mesh j), built from p2p_21, a
    # vertex of i per vertex of j; its p2p[(i, j)] is such a map again. Our map a -> b (a vertex
    # of b per vertex of a) is therefore edge (b, a).
    with Clock() as c:
        fmaps = {(b, a): mesh_p2p_to_FM(m, meshes[b], meshes[a], dims=cz["K"]) for (a, b), m in pairwise.items()}
        net = FMN(meshes, maps_dict=fmaps)
        # zoomout_refine ends with compute_maps, which drops the point maps; the last ones it
        # computed (on the complete meshes, through the CCLB) are CZO's output: keep a copy.
        last = {}
        compute_p2p = net.compute_p2p

        def keep(*a, **kw):
            compute_p2p(*a, **kw)
            last.clear()
            last.update(net.p2p)

        net.compute_p2p = keep
        net.zoomout_refine(**{k: v for k, v in cz.items() if k != "K"}, verbose=False)
    times["czo_cpu"], times["czo_wall"] = c.cpu, c.wall
    czo = {(a, b): np.asarray(last[(b, a)]) for (a, b) in edges}
    for (a, b), m in czo.items():
        if len(m) != meshes[a].n_vertices:
            raise AssertionError(f"CZO map {names[a]} -> {names[b]} has {len(m)} entries")
    return pairwise, czo, times


def fmt(x, digits=4):
    return "–" if x is None else f"{x:.{digits}f}"


def main():
    args = parse_args()
    folder_name, pipeline, default_glob = DATASETS[args.dataset]
    glob = args.glob or default_glob
    folder = args.data / folder_name
    if not args.bin.is_file():
        sys.exit(f"{args.bin} not found: run `cargo build --release` first (or give --bin)")
    work = args.work or Path(tempfile.mkdtemp(prefix="cycomatch-peer-standard-collection-"))
    work.mkdir(parents=True, exist_ok=True)
    cache = args.cache or work / "cache"
    if args.cache is None and cache.exists():
        shutil.rmtree(cache)  # a fresh cache: ours is timed cold
    names = sorted(p.stem for p in (folder / "off").glob("*.off") if fnmatch.fnmatchcase(p.stem, glob))
    edges = [(a, b) for a in range(len(names)) for b in range(len(names)) if a != b]
    cz = czo_settings(args)
    print(f"{folder_name} `{glob}`: {len(names)} shapes, {len(edges)} directed edges; work {work}\n"
          f"{settings_line()}\npyFM FMN: K={cz['K']} initial maps (mesh_p2p_to_FM of the pairwise maps), "
          f"zoomout_refine({', '.join(f'{k}={v!r}' for k, v in cz.items() if k != 'K')})", file=sys.stderr, flush=True)

    print(f"cycomatch run ({'warm, store ' + str(cache) if args.cache else 'cold'}) ...", file=sys.stderr, flush=True)
    run, run_cpu, run_wall = cycomatch(args, pipeline, glob, cache, "run", "--json", "--quiet")
    if run.get("shapes", len(names)) != len(names) or run.get("edges", len(edges)) != len(edges):
        sys.exit(f"cycomatch's collection has {run.get('shapes')} shapes / {run.get('edges')} edges, "
                 f"this script found {len(names)} / {len(edges)}")
    print(f"  {run_cpu:.0f} s CPU, {run_wall:.0f} s wall", file=sys.stderr, flush=True)

    key = json.dumps({"pairwise": settings_key(), "czo": cz, "names": names}, sort_keys=True)
    store = args.pyfm_maps or work / "pyfm"
    meta = store / "pyfm.json"
    if meta.is_file() and json.loads(meta.read_text()).get("settings") == key:
        pyfm_times = json.loads(meta.read_text())["times"]
        reused = True
        print(f"pyFM maps and times reused from {store}", file=sys.stderr, flush=True)
    else:
        print("pyFM ...", file=sys.stderr, flush=True)
        with contextlib.redirect_stdout(sys.stderr):  # pyFM prints progress
            pairwise, czo, pyfm_times = run_pyfm(args, folder, names, edges)
        write_maps(store / "pairwise", names, pairwise)
        write_maps(store / "czo", names, czo)
        meta.write_text(json.dumps({"settings": key, "times": pyfm_times}, indent=1))
        reused = False
        print(f"  pyFM {json.dumps({k: round(v, 1) for k, v in pyfm_times.items()})}", file=sys.stderr, flush=True)

    ev, _, _ = cycomatch(args, pipeline, glob, cache, "eval", "--json", "--quiet", "--out", str(work / "eval"),
                         "--external", f"pyfm_pairwise={store / 'pairwise'}",
                         "--external", f"pyfm_czo={store / 'czo'}")
    methods = ev["methods"]
    (work / "eval.json").write_text(json.dumps(ev))

    pyfm_pw_cpu = pyfm_times["load_eig_cpu"] + pyfm_times["pairwise_cpu"]
    pyfm_pw_wall = pyfm_times["load_eig_wall"] + pyfm_times["pairwise_wall"]
    rows = [
        ("initial", "cycomatch initial map (the pipeline's [pairwise] init)", None, None),
        ("pairwise", "cycomatch Algorithm 1 (pairwise)", None, None),
        ("refined", "cycomatch consistency refinement (`cycomatch run`" + (", warm store" if args.cache else "") + ")",
         run_cpu, run_wall),
        ("consistent_zoomout", "cycomatch Consistent ZoomOut", None, None),
        ("pyfm_pairwise", f"pyFM {pyfm_version()} standard pipeline per edge", pyfm_pw_cpu, pyfm_pw_wall),
        ("pyfm_czo", "pyFM Consistent ZoomOut from those maps",
         pyfm_pw_cpu + pyfm_times["czo_cpu"], pyfm_pw_wall + pyfm_times["czo_wall"]),
    ]
    stages = run.get("stages", {})
    stage_s = {k: v["compute_seconds"] for k, v in stages.items() if v.get("computed", 0) > 0}
    lines = [
        f"### {folder_name} `{glob}`: {len(names)} shapes, {len(edges)} directed edges",
        "",
        settings_line() + f"; per edge, each mesh decomposed once for the collection. pyFM CZO: "
        f"`FMN(meshes, maps)` from K={cz['K']} functional maps of the pairwise point maps, "
        f"`zoomout_refine({', '.join(f'{k}={v!r}' for k, v in cz.items() if k != 'K')})` "
        f"(FMN_base.ipynb; k {cz['K']} -> {cz['K'] + cz['nit'] * cz['step']}). "
        f"cycomatch: `cycomatch run {pipeline}` "
        + ("on a store that already held some of its stages (times warm, not cold)" if args.cache else "cold (fresh cache)")
        + (f" with `--set {' '.join(args.set)}`" if args.set else "") + ". One evaluator: "
        "`cycomatch eval --external`. CPU s = the whole pipeline that produced the row's maps (ours: "
        "the cold run's user+sys, which also produced the rows above it; pyFM: this process's "
        "process_time, the CZO row includes the pairwise pipeline it starts from).",
        "",
        "| method | mean err / diameter | err / √area | flip rate | cycle error | CPU s (whole pipeline) | wall s |",
        "|---|---|---|---|---|---|---|",
    ]
    for key_, label, cpu, wall in rows:
        m = methods.get(key_)
        if m is None:
            continue
        lines.append(f"| {label} | {fmt(m['mean_error_diameter'])} | {fmt(m['mean_error_sqrt_area'])} | "
                     f"{fmt(m['flip_rate'], 3)} | {fmt(m['cycle_error'])} | {fmt(cpu, 0)} | {fmt(wall, 0)} |")
    lines += [
        "",
        f"pyFM split (CPU s): load + eigendecompositions {pyfm_times['load_eig_cpu']:.1f} "
        f"({len(names)} meshes), per-edge descriptors {pyfm_times['pairwise_preprocess_cpu']:.1f}, "
        f"fits {pyfm_times['pairwise_fit_cpu']:.1f}, ZoomOuts {pyfm_times['pairwise_zoomout_cpu']:.1f}, "
        f"CZO {pyfm_times['czo_cpu']:.1f}" + (" (reused from --pyfm-maps)" if reused else "") + ". "
        f"cycomatch stages' compute s (summed over instances; with 2 threads these can exceed wall): "
        + ", ".join(f"{k} {v:.1f}" for k, v in sorted(stage_s.items())) + ".",
    ]
    table = "\n".join(lines)
    print(table)
    if args.markdown:
        args.markdown.write_text(table + "\n")
    if not args.keep_cache and args.cache is None:
        shutil.rmtree(cache, ignore_errors=True)


if __name__ == "__main__":
    main()
