#!/usr/bin/env python3
"""Peer benchmark on one collection: cycomatch against pyFM, one table.

The same collection (a FAUST_r subject, or a TOSCA_r category), the same SHOT initial maps
(cycomatch's, exported), and the same evaluator (`cycomatch eval --external`) for every method:

  cycomatch: initial SHOT map, Algorithm 1 (pairwise), the consistency refinement (refined)
             and, with --czo, cycomatch's Consistent ZoomOut;
  pyFM:      ZoomOut per edge (pyFM.refine.zoomout.mesh_zoomout_refine_p2p, k 20 -> 100 step 1)
             and its Consistent ZoomOut (pyFM.FMN.FMN.zoomout_refine, same dimensions), both
             started from the initial maps above, on pyFM's own cotan eigenbases.

Reported per method: mean geodesic error (diameter and sqrt(area) normalised), symmetric-flip
rate, cycle error over every directed 3-cycle, the seconds of the stages that method adds, and
the peak resident memory of the process that computed it. With --write FILE the markdown table
replaces the block between `<!-- peer-collection:begin -->` and `<!-- peer-collection:end -->`
(appended at the end when absent).

Usage (from the repository root; bench/peer_collection.sh does all of it):
  PY=$(bench/venv.sh)
  "$PY" bench/peer_collection.py --dataset faust_r --glob 'tr_reg_00?' --write BENCHMARKS.md
"""

import argparse
import json
import os
import re
import resource
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from peer_pairs import read_map, read_off

ROOT = Path(__file__).resolve().parent.parent
DATASETS = {"faust_r": ("FAUST_r", "pipelines/faust_r_subject.toml"),
            "tosca_r": ("TOSCA_r", "pipelines/tosca_r.toml")}
BEGIN, END = "<!-- peer-collection:begin -->", "<!-- peer-collection:end -->"


def parse_args():
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--dataset", choices=sorted(DATASETS), default="faust_r")
    p.add_argument("--glob", default=None, help="collection filter (default: tr_reg_00? / cat*)")
    p.add_argument("--data", type=Path, default=ROOT.parent / "shared" / "data")
    p.add_argument("--bin", type=Path, default=ROOT / "target" / "release" / "cycomatch")
    p.add_argument("--cache", type=Path, default=None,
                   help="cycomatch cache (default: a fresh temporary one, so cycomatch's times are cold)")
    p.add_argument("--work", type=Path, default=None, help="folder for map files (default: temporary)")
    p.add_argument("--czo", action="store_true", help="also run cycomatch's consistent_zoomout stage")
    p.add_argument("--k-start", type=int, default=20)
    p.add_argument("--k-end", type=int, default=100)
    p.add_argument("--step", type=int, default=1)
    p.add_argument("--czo-subsample", type=int, default=1000,
                   help="pyFM Consistent ZoomOut vertex subsample (its default)")
    p.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                   help="extra cycomatch parameter (e.g. eigenbasis.k=300)")
    p.add_argument("--write", type=Path, default=None, help="markdown file to put the table in")
    p.add_argument("--reuse-pyfm", action="store_true",
                   help="take pyFM's maps and timings from an earlier run in the same --work folder "
                        "(pyfm.json and the map folders) instead of recomputing them: for re-scoring "
                        "after a cycomatch change")
    return p.parse_args()


def peak_rss_mib(who):
    """Peak resident set size so far of this process (SELF) or of its largest waited-for child."""
    r = resource.getrusage(resource.RUSAGE_SELF if who == "self" else resource.RUSAGE_CHILDREN)
    return r.ru_maxrss / 1024.0  # Linux reports KiB


class Cycomatch:
    def __init__(self, args, pipeline, glob, cache):
        self.bin, self.pipeline, self.cache = args.bin, ROOT / pipeline, cache
        self.sets = [f"collection.glob={glob}", f"collection.dir={args.data / DATASETS[args.dataset][0]}"]
        if args.czo:
            self.sets.append("consistent_zoomout.enabled=true")
        self.sets += args.set

    def call(self, *argv):
        cmd = [str(self.bin), *argv, str(self.pipeline)]
        for s in self.sets:
            cmd += ["--set", s]
        env = dict(os.environ, CYCOMATCH_CACHE=str(self.cache))
        t0 = time.perf_counter()
        out = subprocess.run(cmd, capture_output=True, text=True, env=env)
        if out.returncode != 0:
            sys.exit(f"cycomatch failed ({out.returncode}): {' '.join(cmd)}\n{out.stderr}")
        return out.stdout, time.perf_counter() - t0


class PyFM:
    """pyFM's meshes (eigenbases computed once) and its two refiners, in this process."""

    def __init__(self, folder, names, k):
        from pyFM.mesh import TriMesh
        self.meshes, self.process_seconds = [], 0.0
        for n in names:
            v, f = read_off(folder / "off" / f"{n}.off")
            m = TriMesh(v, f, name=n)
            t0 = time.perf_counter()
            m.process(k=k, intrinsic=False, verbose=False)
            self.process_seconds += time.perf_counter() - t0
            self.meshes.append(m)

    def zoomout(self, a, b, init_ab, k_start, k_end, step):
        """Map a -> b (a vertex of b per vertex of a): pyFM's p2p_21 with mesh1 = b, mesh2 = a."""
        from pyFM.refine.zoomout import mesh_zoomout_refine_p2p
        _, p2p_21 = mesh_zoomout_refine_p2p(init_ab, self.meshes[b], self.meshes[a], k_init=k_start,
                                            nit=(k_end - k_start) // step, step=step, return_p2p=True)
        return np.asarray(p2p_21)

    def consistent_zoomout(self, init, k_start, k_end, step, subsample):
        """Consistent ZoomOut over every edge. pyFM keys a network edge (i, j) by the functional
        map FM_ij from mesh i to mesh j, and its p2p[(i, j)] gives a vertex of i per vertex of j,
        so our map a -> b is p2p[(b, a)] and enters as FM_(b, a) = p2p_to_FM(map_ab, b, a)."""
        from pyFM.FMN import FMN
        from pyFM.spectral import mesh_p2p_to_FM
        maps = {(b, a): mesh_p2p_to_FM(m, self.meshes[b], self.meshes[a], dims=k_start)
                for (a, b), m in init.items()}
        net = FMN(self.meshes, maps_dict=maps)
        # Each iteration computes point maps through the CCLB and then functional maps from
        # them, which clears the point maps; the last iteration's (on the complete meshes) are
        # Consistent ZoomOut's output, so keep a copy of every one computed.
        computed = {}
        compute_p2p = net.compute_p2p

        def keep(*a, **kw):
            compute_p2p(*a, **kw)
            computed.update(net.p2p)

        net.compute_p2p = keep
        net.zoomout_refine(nit=(k_end - k_start) // step, step=step, subsample=subsample, verbose=False)
        return {(a, b): np.asarray(computed[(b, a)]) for (a, b) in init}


def write_maps(folder: Path, names, maps):
    folder.mkdir(parents=True, exist_ok=True)
    for (a, b), m in maps.items():
        np.savetxt(folder / f"{names[a]}-to-{names[b]}.map.txt", m, fmt="%d",
                   header=f"cycomatch point map {names[a]} -> {names[b]} (written by pyFM peer)")


def seconds(stages, *names):
    vals = [stages[n]["compute_seconds"] for n in names if n in stages and stages[n]["computed"] > 0]
    return sum(vals) if vals else None


def fmt(x, digits=4):
    return "–" if x is None else f"{x:.{digits}f}"


def main():
    args = parse_args()
    folder_name, pipeline = DATASETS[args.dataset]
    glob = args.glob or ("tr_reg_00?" if args.dataset == "faust_r" else "cat*")
    work = args.work or Path(tempfile.mkdtemp(prefix="cycomatch-peer-collection-"))
    cache = args.cache or work / "cache"
    cy = Cycomatch(args, pipeline, glob, cache)

    print(f"cycomatch run ({glob}, cache {cache}) ...", flush=True)
    out, run_wall = cy.call("run", "--json", "--quiet")
    cy_peak = peak_rss_mib("children")
    run = json.loads(out)
    stages = run["stages"]
    cy.call("export", "--quiet", "--what", "maps", "--method", "initial", "--out", str(work / "export"))
    init_dir = work / "export" / "maps" / "initial"
    files = sorted(init_dir.glob("*-to-*.map.txt"))
    names = sorted({f.name.split("-to-")[0] for f in files})
    index = {n: i for i, n in enumerate(names)}
    init = {}
    for f in files:
        a, b = f.name[: -len(".map.txt")].split("-to-")
        init[(index[a], index[b])] = read_map(f)
    print(f"{len(names)} shapes, {len(init)} edges; pyFM eigenbases (k = {args.k_end}) ...", flush=True)

    timing_file = work / "pyfm.json"
    if args.reuse_pyfm:
        pyfm_timing = json.loads(timing_file.read_text())
        print(f"pyFM maps and timings reused from {work}", flush=True)
    else:
        pyfm = PyFM(args.data / folder_name, names, args.k_end)
        t0 = time.perf_counter()
        zo = {e: pyfm.zoomout(e[0], e[1], m, args.k_start, args.k_end, args.step) for e, m in init.items()}
        zo_seconds = time.perf_counter() - t0
        zo_peak = peak_rss_mib("self")
        write_maps(work / "pyfm_zoomout", names, zo)
        print(f"pyFM ZoomOut {zo_seconds:.1f} s; pyFM Consistent ZoomOut ...", flush=True)
        t0 = time.perf_counter()
        czo = pyfm.consistent_zoomout(init, args.k_start, args.k_end, args.step, args.czo_subsample)
        czo_seconds = time.perf_counter() - t0
        write_maps(work / "pyfm_consistent_zoomout", names, czo)
        pyfm_timing = {"process_seconds": pyfm.process_seconds, "zoomout_seconds": zo_seconds,
                       "zoomout_peak_mib": zo_peak, "czo_seconds": czo_seconds,
                       "czo_peak_mib": peak_rss_mib("self"), "k_end": args.k_end}
        timing_file.write_text(json.dumps(pyfm_timing, indent=1))

    out, _ = cy.call("eval", "--json", "--quiet", "--out", str(work / "eval"),
                     "--external", f"pyfm_zoomout={work / 'pyfm_zoomout'}",
                     "--external", f"pyfm_consistent_zoomout={work / 'pyfm_consistent_zoomout'}")
    ev = json.loads(out)["methods"]

    shape_s = seconds(stages, "eigenbasis", "geodesics", "shot")
    rows = [
        ("initial", "cycomatch SHOT initial map (shared by all)", seconds(stages, "initial_map"), cy_peak),
        ("pairwise", "cycomatch Algorithm 1", seconds(stages, "algorithm1"), cy_peak),
        ("refined", "cycomatch consistency refinement (Eq. 12)", seconds(stages, "consistency"), cy_peak),
        ("consistent_zoomout", "cycomatch Consistent ZoomOut", seconds(stages, "consistent_zoomout"), cy_peak),
        ("pyfm_zoomout", "pyFM ZoomOut", pyfm_timing["zoomout_seconds"], pyfm_timing["zoomout_peak_mib"]),
        ("pyfm_consistent_zoomout", "pyFM Consistent ZoomOut", pyfm_timing["czo_seconds"],
         pyfm_timing["czo_peak_mib"]),
    ]
    cached_any = any(s["cached"] > 0 for s in stages.values())
    run_note = (f"cycomatch run {run_wall:.0f} s wall, partly from the cache (--cache): `–` marks a stage "
                f"taken from the cache, whose time is not measured here"
                if cached_any else
                f"cycomatch cold run {run_wall:.0f} s wall (per-shape stages {fmt(shape_s, 0)} s summed)")
    lines = [
        f"Collection: {folder_name} `{glob}` ({len(names)} shapes, {len(init)} directed edges). "
        f"{run_note}; "
        f"pyFM eigenbases (k = {pyfm_timing['k_end']}) {pyfm_timing['process_seconds']:.0f} s. Seconds are the stage that "
        "method adds (summed over its instances); peak RSS is that of the process that computed it "
        "(cycomatch: the whole run; pyFM: the Python process up to that point).",
        "",
        "| method | error / diameter | error / √area | flip rate | cycle error | seconds | peak RSS (MiB) |",
        "|---|---|---|---|---|---|---|",
    ]
    for key, label, secs, peak in rows:
        m = ev.get(key)
        if m is None:
            continue
        lines.append(f"| {label} | {fmt(m['mean_error_diameter'])} | {fmt(m['mean_error_sqrt_area'])} | "
                     f"{fmt(m['flip_rate'], 3)} | {fmt(m['cycle_error'])} | {fmt(secs, 1)} | {peak:.0f} |")
    table = "\n".join(lines)
    print(table)

    if args.write:
        cmd = "bench/peer_collection.sh " + " ".join(sys.argv[1:])
        block = (f"{BEGIN}\n_Written by `{cmd}` on {time.strftime('%Y-%m-%d %H:%M UTC', time.gmtime())}._\n\n"
                 f"{table}\n{END}")
        text = args.write.read_text() if args.write.exists() else ""
        pattern = re.compile(re.escape(BEGIN) + ".*?" + re.escape(END), re.S)
        text = pattern.sub(lambda _: block, text) if pattern.search(text) else text.rstrip() + "\n\n" + block + "\n"
        args.write.write_text(text)
        print(f"table written to {args.write}")


if __name__ == "__main__":
    main()
