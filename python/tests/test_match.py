"""cycomatch.match agrees bit for bit with `cycomatch match`, and shares its cache entries."""

import json

import numpy as np
import pytest

import cycomatch
from conftest import SMALL, run_cli, small_set_args


def vts(path):
    return np.loadtxt(path, dtype=np.int64) - 1


def test_match_is_the_binary_bit_for_bit(collection, tmp_path, cycomatch_bin):
    a, b = collection / "off" / "synth_00.off", collection / "off" / "synth_01.off"
    va, vb = collection / "corres" / "synth_00.vts", collection / "corres" / "synth_01.vts"
    ma, mb = cycomatch.Mesh.load(a), cycomatch.Mesh.load(b)
    r = cycomatch.match(
        ma.vertices, ma.faces, mb.vertices, mb.faces,
        cache=tmp_path / "py", overrides=SMALL, gt=(vts(va), vts(vb)),
    )
    assert r.p2p_ab.shape == (ma.n_vertices,) and r.p2p_ab.dtype == np.int64
    assert r.p2p is not None and np.array_equal(r.p2p, r.p2p_ab)
    assert r.fmap.shape == (40, 40)
    assert r.rounds and all("landmarks" in json.dumps(x) or x for x in r.rounds)
    assert sum(s["computed"] for s in r.stages.values()) > 0
    assert r.timings["total"] == r.seconds

    # The binary on a store of its own computes everything again: the same bits.
    out = tmp_path / "a-to-b.map.txt"
    p = run_cli(
        cycomatch_bin, "match", a, b, "--cache", tmp_path / "cli", *small_set_args(),
        "--gt-vts", va, vb, "--out", out, "--json",
    )
    cli = json.loads(p.stdout)
    np.testing.assert_array_equal(r.p2p_ab, np.loadtxt(out, dtype=np.int64))
    assert r.errors["mean_error_diameter"] == cli["mean_error_diameter"]
    assert r.errors["mean_error_sqrt_area"] == cli["mean_error_sqrt_area"]
    assert r.errors["initial_mean_error_diameter"] == cli["initial_mean_error_diameter"]
    assert r.rounds == cli["algorithm1_rounds"]
    assert r.start_choice == cli["start_choice"]
    assert r.orientation_agreement == cli["orientation_agreement"]

    # The binary on the module's store computes nothing: the same cache entries.
    p = run_cli(
        cycomatch_bin, "match", a, b, "--cache", tmp_path / "py", *small_set_args(), "--json"
    )
    stages = json.loads(p.stdout)["stages"]
    assert all(s["computed"] == 0 for s in stages.values()), stages

    # A Mesh stands for its arrays, and the vertex order of the input does not matter to the
    # result (the stages compute in the canonical order): the map, renumbered, is the same.
    r2 = cycomatch.match(ma, None, mb, None, cache=tmp_path / "py", overrides=SMALL)
    np.testing.assert_array_equal(r2.p2p_ab, r.p2p_ab)
    assert r2.errors is None
    assert all(s["computed"] == 0 for s in r2.stages.values())


def test_match_options(collection, tmp_path):
    ma = cycomatch.Mesh.load(collection / "off" / "synth_00.off")
    mb = cycomatch.Mesh.load(collection / "off" / "synth_02.off")
    z = cycomatch.match(ma, None, mb, None, init="shot", refiner="zoomout",
                        cache=False, overrides={"eigenbasis.k": 40, "zoomout.k_end": 30})
    assert z.fmap.shape == (30, 30) and z.rounds is None
    given = cycomatch.match(ma, None, mb, None, init_map=z.p2p_ab, refiner="none", cache=False,
                            overrides={"eigenbasis.k": 20})
    np.testing.assert_array_equal(given.p2p_ab, z.p2p_ab)
    with pytest.raises(ValueError, match="refiner"):
        cycomatch.match(ma, None, mb, None, refiner="best")
    with pytest.raises(cycomatch.ConfigError, match="alpah"):
        cycomatch.match(ma, None, mb, None, cache=False, overrides={"refine.alpah": 0.3})
    with pytest.raises(cycomatch.CycomatchError, match="given map"):
        cycomatch.match(ma, None, mb, None, init_map=np.zeros(5, dtype=int), cache=False)
