"""Peer timing for the geodesics benchmark: potpourri3d (geometry-central) fast marching and
heat method, per source, single-threaded, on the same meshes as bench/geodesic.rs.

Usage: PY=$(bench/venv.sh); "$PY" bench/peer_geodesics.py [--sources K] [shape ...]
Shapes are paths relative to ../shared/data. The full all-pairs time is extrapolated as
n x (time per source), stated as such: running every source would take minutes per mesh.
Also prints the mean distance from vertex 0, to check that both sides compute the same thing.
"""
import os
import sys
import time

import numpy as np
import potpourri3d as pp3d

DEFAULT = ["FAUST_r/off/tr_reg_000.off", "FAUST_orig/off/tr_reg_000.off", "SCAPE_orig/off/mesh000.off"]


def per_source(f, n, k):
    sources = [i * n // k for i in range(k)]
    t, c = time.perf_counter(), time.process_time()
    for s in sources:
        f(s)
    return 1e3 * (time.perf_counter() - t) / k, 1e3 * (time.process_time() - c) / k


def main():
    args = sys.argv[1:]
    k = 50
    if "--sources" in args:
        i = args.index("--sources")
        k = int(args[i + 1])
        del args[i : i + 2]
    shapes = args or DEFAULT
    data = os.path.join(os.path.dirname(os.path.abspath(__file__)), "..", "..", "shared", "data")
    if not os.path.isdir(data):
        print("skipping: ../shared/data not found")
        return
    print(f"potpourri3d, single thread, {k} sources per mesh: ms per source (wall / cpu)")
    print("| shape | n | fast marching per source | extrapolated n sources (s, 1 thread) | heat per source | mean d from vertex 0 (fmm) |")
    print("|---|---|---|---|---|---|")
    for shape in shapes:
        V, F = pp3d.read_mesh(os.path.join(data, shape))
        n = V.shape[0]
        fmm = pp3d.MeshFastMarchingDistanceSolver(V, F)
        try:
            fmm.compute_distance([[(0, [])]])
        except RuntimeError as e:
            # geometry-central's fast marching refuses non-manifold input (SCAPE_orig has a
            # duplicated flap face and, without it, a non-manifold vertex: V - E + F = 1).
            print(f"| {shape} | {n} | refused: {e} | - | - | - |")
            continue
        fm = per_source(lambda s: fmm.compute_distance([[(s, [])]]), n, k)
        heat = pp3d.MeshHeatMethodDistanceSolver(V, F)
        heat.compute_distance(0)  # factorisation happens on first use
        ht = per_source(lambda s: heat.compute_distance(s), n, k)
        d0 = np.asarray(fmm.compute_distance([[(0, [])]])).ravel()
        print(f"| {shape} | {n} | {fm[0]:.3f} / {fm[1]:.3f} | {n * fm[1] / 1e3:.1f} | {ht[0]:.3f} / {ht[1]:.3f} | {d0.mean():.5f} |")


if __name__ == "__main__":
    main()
