#!/usr/bin/env python3
"""Midpoint subdivision of an OFF mesh (each triangle into four), for the large-shape benchmark
(BENCHMARKS.md, "Large shapes through sampled geodesics"). New vertices are numbered by their
edge's sorted vertex pair, so two meshes with identical triangles (an identity collection such
as TOSCA_orig) stay in vertex-to-vertex correspondence after subdivision.

Usage: subdivide_midpoint.py IN.off OUT.off [ROUNDS]"""
import sys


def read_off(path):
    with open(path) as f:
        tokens = f.read().split()
    assert tokens[0] == "OFF", path
    nv, nf = int(tokens[1]), int(tokens[2])
    p = 4
    verts = [tuple(float(t) for t in tokens[p + 3 * i:p + 3 * i + 3]) for i in range(nv)]
    p += 3 * nv
    faces = []
    for _ in range(nf):
        k = int(tokens[p])
        assert k == 3, "triangles only"
        faces.append(tuple(int(t) for t in tokens[p + 1:p + 4]))
        p += 4
    return verts, faces


def subdivide(verts, faces):
    edges = sorted({(min(a, b), max(a, b)) for f in faces for a, b in ((f[0], f[1]), (f[1], f[2]), (f[2], f[0]))})
    index = {}
    out = list(verts)
    for a, b in edges:
        index[(a, b)] = len(out)
        out.append(tuple((x + y) / 2 for x, y in zip(verts[a], verts[b])))
    mid = lambda a, b: index[(min(a, b), max(a, b))]
    new_faces = []
    for a, b, c in faces:
        ab, bc, ca = mid(a, b), mid(b, c), mid(c, a)
        new_faces += [(a, ab, ca), (ab, b, bc), (ca, bc, c), (ab, bc, ca)]
    return out, new_faces


def main():
    src, dst = sys.argv[1], sys.argv[2]
    rounds = int(sys.argv[3]) if len(sys.argv) > 3 else 1
    verts, faces = read_off(src)
    for _ in range(rounds):
        verts, faces = subdivide(verts, faces)
    with open(dst, "w") as f:
        f.write(f"OFF\n{len(verts)} {len(faces)} 0\n")
        f.writelines(f"{x!r} {y!r} {z!r}\n" for x, y, z in verts)
        f.writelines(f"3 {a} {b} {c}\n" for a, b, c in faces)


if __name__ == "__main__":
    main()
