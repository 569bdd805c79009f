"""Match two shapes of ../shared/data (FAUST_r) and show the colour transfer.

Run from the repository (after `pip install ./python`):

    python python/examples/match_two_shapes.py [SOURCE TARGET]

SOURCE and TARGET are shape names of FAUST_r (default tr_reg_000 and tr_reg_001), or two mesh
files. The target is coloured by position; the source takes, through the map, the colour of the
vertex it is matched to, so a good map shows the same colours on the same body parts. With
ground truth (FAUST_r's corres/*.vts) it prints the mean geodesic error. The picture uses
polyscope when installed, else matplotlib, else it is skipped (the numbers are printed anyway).
Set CYCOMATCH_DATA to another data folder if ../shared/data is not beside the repository.
"""

import os
import pathlib
import sys

import numpy as np

import cycomatch

HERE = pathlib.Path(__file__).resolve()
DATA = pathlib.Path(os.environ.get("CYCOMATCH_DATA", HERE.parents[3] / "shared" / "data"))


def locate(arg):
    """A mesh path and its .vts ground truth (or None) for a FAUST_r name or a file."""
    p = pathlib.Path(arg)
    if p.suffix in (".off", ".obj", ".ply"):
        return p, None
    mesh = DATA / "FAUST_r" / "off" / f"{arg}.off"
    vts = DATA / "FAUST_r" / "corres" / f"{arg}.vts"
    return mesh, (vts if vts.exists() else None)


def position_colours(vertices):
    """RGB in [0, 1] from each vertex's position in the bounding box."""
    lo, hi = vertices.min(axis=0), vertices.max(axis=0)
    return (vertices - lo) / np.where(hi > lo, hi - lo, 1.0)


def show(a, b, colours_a, colours_b):
    try:
        import polyscope as ps

        ps.init()
        shift = np.array([1.0, 0.0, 0.0]) * (np.ptp(b.vertices[:, 0]) * 1.2)
        ps.register_surface_mesh("source (colours pulled back)", a.vertices, a.faces).add_color_quantity(
            "transfer", colours_a, enabled=True
        )
        ps.register_surface_mesh("target", b.vertices + shift, b.faces).add_color_quantity(
            "position", colours_b, enabled=True
        )
        ps.show()
        return
    except ImportError:
        pass
    try:
        import matplotlib

        if not os.environ.get("DISPLAY"):
            matplotlib.use("Agg")
        import matplotlib.pyplot as plt
    except ImportError:
        print("neither polyscope nor matplotlib is installed: no picture")
        return
    fig = plt.figure(figsize=(10, 5))
    for k, (m, c, title) in enumerate(
        [(a, colours_a, f"{a.name} (colours through the map)"), (b, colours_b, f"{b.name}")]
    ):
        ax = fig.add_subplot(1, 2, k + 1, projection="3d")
        v, f = m.vertices, m.faces
        face_colours = c[f].mean(axis=1)
        ax.plot_trisurf(v[:, 0], v[:, 2], v[:, 1], triangles=f, color="white", linewidth=0)
        ax.collections[-1].set_facecolor(face_colours)
        ax.view_init(elev=5, azim=-90)  # front view: x right, y (the third plotted axis) up
        ax.set_box_aspect(np.ptp(v[:, [0, 2, 1]], axis=0))
        ax.set_title(title)
        ax.set_axis_off()
    out = pathlib.Path("match_two_shapes.png")
    if matplotlib.get_backend().lower() == "agg":
        fig.savefig(out, dpi=120)
        print(f"picture written to {out}")
    else:
        plt.show()


def main():
    names = sys.argv[1:3] if len(sys.argv) >= 3 else ["tr_reg_000", "tr_reg_001"]
    (pa, ga), (pb, gb) = locate(names[0]), locate(names[1])
    if not pa.exists() or not pb.exists():
        sys.exit(f"{pa} or {pb} not found: put the data in ../shared/data or set CYCOMATCH_DATA")
    a, b = cycomatch.Mesh.load(pa), cycomatch.Mesh.load(pb)
    print(a, b, sep="\n")
    gt = None
    if ga is not None and gb is not None:
        # .vts lines are 1-based template indices: line k of both files is the same point.
        gt = (np.loadtxt(ga, dtype=np.int64) - 1, np.loadtxt(gb, dtype=np.int64) - 1)
    # Through the store (.cycomatch-cache here): a second run is a cache hit.
    r = cycomatch.match(a.vertices, a.faces, b.vertices, b.faces, gt=gt, names=(a.name, b.name))
    print(r)
    if r.errors:
        print(f"mean geodesic error: {r.errors['mean_error_diameter']:.4f} of B's diameter "
              f"(initial map {r.errors['initial_mean_error_diameter']:.4f})")
    # For each vertex i of A, r.p2p_ab[i] is its vertex of B: pull B's colours back to A.
    colours_b = position_colours(b.vertices)
    colours_a = colours_b[r.p2p_ab]
    show(a, b, colours_a, colours_b)


if __name__ == "__main__":
    main()
