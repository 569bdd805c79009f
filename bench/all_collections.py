#!/usr/bin/env python3
"""Cycle error of the collection stages on every benchmark collection (issue #6), one command.

For each collection (the eight FAUST_r subjects of ../shared/data, tr_reg_00? .. tr_reg_07?, and the TOSCA_r cat
and dog) this runs the whole cycomatch pipeline cold, Consistent ZoomOut included, and reads the
evaluation that `cycomatch run --json` prints: mean geodesic error (diameter-normalised) and cycle
error over every directed 3-cycle of the per-edge maps (`pairwise`: Algorithm 1), of the
consistency refinement (`refined`) and of Consistent ZoomOut (`consistent_zoomout`).

    python3 bench/all_collections.py                      # all ten collections
    python3 bench/all_collections.py --only faust_r_3     # one of them (repeatable)
    python3 bench/all_collections.py --write BENCHMARKS.md

Only the Python standard library is used. Each collection gets its own fresh cache under --work
(deleted after it is read unless --keep), so every time in the table is a cold run. The per
collection results are also kept as JSON files under --work; --reuse reads those instead of
running again (to rebuild the table after an interrupted run).
"""

import argparse
import datetime
import json
import os
import shutil
import subprocess
import sys
import time

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


def collections():
    """(name, pipeline file, --set overrides) of every benchmark collection."""
    out = []
    for s in range(8):
        out.append(
            (
                f"faust_r_{s}",
                "pipelines/faust_r_subject.toml",
                [f"collection.glob=tr_reg_0{s}?"],
            )
        )
    for animal in ("cat", "dog"):
        out.append((f"tosca_r_{animal}", "pipelines/tosca_r.toml", [f"collection.glob={animal}*"]))
    return out


def run_collection(binary, pipeline, sets, work, name, keep):
    """Runs one collection cold and returns the parsed `run --json` document."""
    cache = os.path.join(work, name, "cache")
    out = os.path.join(work, name, "out")
    shutil.rmtree(os.path.join(work, name), ignore_errors=True)
    os.makedirs(out)
    args = [binary, "run", os.path.join(ROOT, pipeline), "--quiet", "--json"]
    for s in sets + ["consistent_zoomout.enabled=true", f"export.dir={out}"]:
        args += ["--set", s]
    env = dict(os.environ, CYCOMATCH_CACHE=cache)
    started = time.time()
    proc = subprocess.run(args, env=env, capture_output=True, text=True)
    wall = time.time() - started
    if proc.returncode != 0:
        sys.stderr.write(proc.stderr)
        raise SystemExit(f"{name}: cycomatch run failed with status {proc.returncode}")
    doc = json.loads(proc.stdout)
    doc["bench_wall_seconds"] = wall
    if not keep:
        shutil.rmtree(cache, ignore_errors=True)
    return doc


def row(name, doc):
    methods = doc["evaluation"]["methods"]
    stages = doc["stages"]

    def pick(method):
        m = methods.get(method)
        if m is None:
            return None
        return m["mean_error_diameter"], m["cycle_error"]

    pair, ref, czo = pick("pairwise"), pick("refined"), pick("consistent_zoomout")
    return {
        "name": name,
        "shapes": doc["shapes"],
        "edges": doc["edges"],
        "pairwise": pair,
        "refined": ref,
        "czo": czo,
        "ratio": ref[1] / pair[1] if pair and ref else None,
        "error_not_higher": ref[0] <= pair[0] if pair and ref else None,
        "seconds": doc["seconds"],
        "consistency_seconds": stages.get("consistency", {}).get("compute_seconds"),
        "czo_seconds": stages.get("consistent_zoomout", {}).get("compute_seconds"),
    }


def fmt_pair(p):
    return "–" if p is None else f"{p[0]:.4f} / {p[1]:.4f}"


def fmt_s(x):
    return "–" if x is None else f"{x:.0f}"


def table(rows, command):
    when = datetime.datetime.now(datetime.timezone.utc).strftime("%Y-%m-%d %H:%M UTC")
    lines = [
        f"_Written by `{command}` on {when}; load average before the first run "
        f"{os.getloadavg()[0]:.2f} (2 cores)._",
        "",
        "Each collection run cold (its own empty cache), Consistent ZoomOut enabled. Values are mean "
        "geodesic error / diameter and cycle error over every directed 3-cycle (diameter-normalised). "
        "Ratio = refined cycle error ÷ pairwise cycle error (target ≤ 0.5); error ok = the refined mean "
        "error is not higher than the pairwise one. Seconds: the whole cold run (wall), the consistency "
        "stage and Consistent ZoomOut (their own compute time).",
        "",
        "| collection | shapes | edges | pairwise (Algorithm 1) | refined | ratio | error ok "
        "| Consistent ZoomOut | run s | consistency s | CZO s |",
        "|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for r in rows:
        ratio = "–" if r["ratio"] is None else f"{r['ratio']:.2f}"
        ok = {None: "–", True: "yes", False: "**no**"}[r["error_not_higher"]]
        lines.append(
            f"| {r['name']} | {r['shapes']} | {r['edges']} | {fmt_pair(r['pairwise'])} "
            f"| {fmt_pair(r['refined'])} | {ratio} | {ok} | {fmt_pair(r['czo'])} "
            f"| {fmt_s(r['seconds'])} | {fmt_s(r['consistency_seconds'])} | {fmt_s(r['czo_seconds'])} |"
        )
    return "\n".join(lines) + "\n"


def write_between_markers(path, text):
    begin, end = "<!-- collections:begin -->", "<!-- collections:end -->"
    with open(path) as f:
        doc = f.read()
    block = f"{begin}\n{text}{end}"
    if begin in doc and end in doc:
        head, rest = doc.split(begin, 1)
        _, tail = rest.split(end, 1)
        doc = head + block + tail
    else:
        doc = doc.rstrip("\n") + "\n\n## Collection stages on every benchmark collection\n\n" + block + "\n"
    with open(path, "w") as f:
        f.write(doc)


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--bin", default=os.path.join(ROOT, "target/release/cycomatch"))
    ap.add_argument("--work", default="/tmp/cycomatch-collections")
    ap.add_argument("--only", action="append", help="collection name (repeatable), e.g. faust_r_3")
    ap.add_argument("--keep", action="store_true", help="keep each collection's cache")
    ap.add_argument("--reuse", action="store_true", help="read results already under --work")
    ap.add_argument("--write", help="put the table between markers in this markdown file")
    a = ap.parse_args()
    if not os.path.exists(a.bin):
        subprocess.run(["cargo", "build", "--release"], cwd=ROOT, check=True)
    chosen = [c for c in collections() if not a.only or c[0] in a.only]
    if a.only and len(chosen) != len(a.only):
        known = ", ".join(c[0] for c in collections())
        raise SystemExit(f"--only: unknown collection among {a.only}; known: {known}")
    rows = []
    for name, pipeline, sets in chosen:
        result = os.path.join(a.work, f"{name}.json")
        if a.reuse and os.path.exists(result):
            with open(result) as f:
                doc = json.load(f)
        else:
            sys.stderr.write(f"{name}: running cold ...\n")
            doc = run_collection(a.bin, pipeline, sets, a.work, name, a.keep)
            with open(result, "w") as f:
                json.dump(doc, f)
        r = row(name, doc)
        sys.stderr.write(
            f"{name}: pairwise {fmt_pair(r['pairwise'])}, refined {fmt_pair(r['refined'])}, "
            f"CZO {fmt_pair(r['czo'])}, {r['seconds']:.0f} s\n"
        )
        rows.append(r)
    command = "python3 bench/all_collections.py " + " ".join(sys.argv[1:])
    text = table(rows, command.strip())
    print(text)
    if a.write:
        write_between_markers(a.write, text)


if __name__ == "__main__":
    main()
