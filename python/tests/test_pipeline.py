"""Pipeline: a run from Python and then from the CLI share the cache; eval, maps, report."""

import json

import numpy as np
import pytest

import cycomatch
from conftest import run_cli


def pipeline_file(tmp_path, collection, extra=""):
    p = tmp_path / "p.toml"
    p.write_text(
        f'name = "pytest"\n[collection]\ndir = "{collection}"\nground_truth = "vts"\n'
        f'[cache]\ndir = "{tmp_path / "store"}"\n'
        "[eigenbasis]\nk = 40\n[refine]\nk = 40\n[descriptor_fit]\ndescriptor_k = 40\n" + extra
    )
    return p


def test_python_then_cli_computes_nothing(collection, tmp_path, cycomatch_bin):
    p = pipeline_file(tmp_path, collection)
    pl = cycomatch.Pipeline.load(p)
    assert pl.name == "pytest" and pl.shapes == ["synth_00", "synth_01", "synth_02"]
    assert all(t["state"] != "fresh" for t in pl.status())
    summary = pl.run(progress=False)
    assert sum(s["computed"] for s in summary["stages"].values()) > 0
    assert all(t["state"] == "fresh" for t in pl.status())

    cli = json.loads(run_cli(cycomatch_bin, "run", p, "--json", "--quiet").stdout)
    assert all(s["computed"] == 0 for s in cli["stages"].values()), cli["stages"]
    assert sum(s["cached"] for s in cli["stages"].values()) > 0

    # The maps are the CLI's files, direction in the key: (source, target).
    maps = pl.maps()
    assert ("synth_00", "synth_01") in maps and len(maps) == 6
    m = maps[("synth_00", "synth_01")]
    assert m.dtype == np.int64 and m.shape == (642,)
    exported = cli["output"] + "/maps/pairwise/synth_00-to-synth_01.map.txt"
    np.testing.assert_array_equal(m, np.loadtxt(exported, dtype=np.int64))
    assert set(pl.maps("initial")) == set(maps)
    with pytest.raises(cycomatch.CycomatchError, match="pairwise"):
        pl.maps("nope")


def test_eval_and_geodesic_error_are_the_cli_numbers(collection, tmp_path, cycomatch_bin):
    p = pipeline_file(tmp_path, collection)
    pl = cycomatch.Pipeline.load(p)
    ev = pl.eval(as_frame=False)
    cli = json.loads(run_cli(cycomatch_bin, "eval", p, "--json").stdout)
    assert ev["methods"] == cli["methods"]
    maps = pl.maps()
    gt = {s: np.loadtxt(collection / "corres" / f"{s}.vts", dtype=np.int64) - 1 for s in pl.shapes}
    for e in cli["methods"]["pairwise"]["edges"]:
        s, t = e["source"], e["target"]
        mesh_t = cycomatch.Mesh.load(collection / "off" / f"{t}.off", cache=tmp_path / "store")
        got = cycomatch.geodesic_error(maps[(s, t)], gt[s], gt[t], mesh_t)
        assert got["mean_error_diameter"] == e["mean_error_diameter"]
        assert got["mean_error_sqrt_area"] == e["mean_error_sqrt_area"]
        # From the matrix itself, in the file's vertex order: the same figures.
        d = mesh_t.geodesics()
        got = cycomatch.geodesic_error(maps[(s, t)], gt[s], gt[t], d, area=mesh_t.area)
        assert got["mean_error_diameter"] == e["mean_error_diameter"]
        assert got["mean_error_sqrt_area"] == e["mean_error_sqrt_area"]
        assert got["per_point"].shape == gt[s].shape
    pytest.importorskip("pandas")
    df = pl.eval()
    assert {"method", "source", "target", "mean_error_diameter"} <= set(df.columns)
    row = df[(df.method == "pairwise") & (df.source == "synth_00") & (df.target == "synth_01")]
    assert len(row) == 1


def test_report(collection, tmp_path):
    pl = cycomatch.Pipeline.load(pipeline_file(tmp_path, collection))
    out = pl.report(tmp_path / "r.html")
    assert out.read_text().lstrip().lower().startswith("<!doctype html")


def test_bad_pipeline_names_file_line_and_key(collection, tmp_path, cycomatch_bin):
    p = pipeline_file(tmp_path, collection, extra="[zoomout]\nk_ned = 3\n")
    with pytest.raises(cycomatch.ConfigError) as e:
        cycomatch.Pipeline.load(p)
    assert str(p) in str(e.value) and "k_ned" in str(e.value) and "line" in str(e.value)
    cli = run_cli(cycomatch_bin, "status", p, check=False)
    assert cli.returncode != 0 and str(e.value) in cli.stderr
    # A bad override names the --set argument it came from.
    with pytest.raises(cycomatch.ConfigError, match=r'--set "refine\.alpha=.*expected f64'):
        cycomatch.Pipeline.load(pipeline_file(tmp_path, collection), overrides={"refine.alpha": "x"})
    with pytest.raises(cycomatch.MissingFileError):
        cycomatch.Pipeline.load(tmp_path / "none.toml")


def test_npy_export_is_what_numpy_and_the_module_read(collection, tmp_path, cycomatch_bin):
    p = pipeline_file(tmp_path, collection)
    pl = cycomatch.Pipeline.load(p)
    out = tmp_path / "x"
    run_cli(cycomatch_bin, "export", p, "--quiet", "--out", out,
            "--format", "text,npy", "--what", "maps,fmaps,eigenbases")
    maps, fmaps = pl.maps(), pl.fmaps()
    assert len(fmaps) == 6
    for (s, t), m in maps.items():
        got = np.load(out / "maps" / "pairwise" / f"{s}-to-{t}.map.npy")
        assert got.dtype == np.int64 and got.shape == m.shape
        np.testing.assert_array_equal(got, m)
        np.testing.assert_array_equal(got, np.loadtxt(out / "maps" / "pairwise" / f"{s}-to-{t}.map.txt", dtype=np.int64))
        f = np.load(out / "fmaps" / "pairwise" / f"{s}-to-{t}.fmap.npy")
        assert f.dtype == np.float64 and f.shape == (40, 40)
        np.testing.assert_array_equal(f, fmaps[(s, t)])
    # The functional maps are read-only views of the store.
    from test_mesh import backing_file

    c = fmaps[("synth_00", "synth_01")]
    assert not c.flags.writeable and "cas" in (backing_file(c) or "")
    mesh = cycomatch.Mesh.load(collection / "off" / "synth_01.off", cache=tmp_path / "store")
    e = mesh.eigenbasis(40)
    for part, ours in (("evals", e.values), ("evecs", e.vectors), ("mass", e.mass)):
        got = np.load(out / "eigenbases" / f"synth_01.{part}.npy")
        assert got.dtype == np.float64 and got.shape == ours.shape
        np.testing.assert_array_equal(got, ours)
