"""Mesh: loading, arrays, per-shape stages; views where promised."""

import numpy as np
import pytest

import cycomatch


def mapped_files():
    """(start, end, path) of every file-backed mapping of this process."""
    out = []
    with open("/proc/self/maps") as f:
        for line in f:
            parts = line.split(maxsplit=5)
            if len(parts) == 6:
                lo, hi = (int(x, 16) for x in parts[0].split("-"))
                out.append((lo, hi, parts[5].strip()))
    return out


def backing_file(array):
    """The file the array's data lies in (memory-mapped), or None."""
    address = array.__array_interface__["data"][0]
    for lo, hi, path in mapped_files():
        if lo <= address < hi:
            return path
    return None


def read_off(path):
    lines = [l for l in open(path).read().split("\n") if l.strip() and not l.startswith("#")]
    assert lines[0].strip() == "OFF"
    nv, nf = map(int, lines[1].split()[:2])
    v = np.array([list(map(float, l.split()[:3])) for l in lines[2 : 2 + nv]])
    f = np.array([list(map(int, l.split()[1:4])) for l in lines[2 + nv : 2 + nv + nf]])
    return v, f


def test_load_keeps_the_file(collection):
    path = collection / "off" / "synth_00.off"
    m = cycomatch.Mesh.load(path)
    v, f = read_off(path)
    assert m.name == "synth_00"
    assert m.vertices.dtype == np.float64 and m.vertices.shape == (642, 3)
    assert m.faces.dtype == np.int64 and m.faces.shape == (1280, 3)
    np.testing.assert_array_equal(m.vertices, v)
    np.testing.assert_array_equal(m.faces, f)
    # The same mesh from arrays has the same content digest (the cache key's input).
    assert cycomatch.Mesh(v, f, name="x").digest == m.digest
    # ... and so has any renumbering of it.
    perm = np.random.default_rng(0).permutation(len(v))
    inverse = np.argsort(perm)
    assert cycomatch.Mesh(v[perm], inverse[f]).digest == m.digest


def test_geodesics_are_read_only_views_of_the_store(collection, tmp_path):
    m = cycomatch.Mesh.load(collection / "off" / "synth_00.off", cache=tmp_path / "store")
    d = m.geodesics(order="canonical")
    assert d.shape == (642, 642) and d.dtype == np.float32
    assert not d.flags.writeable and not d.flags.owndata
    assert type(d.base).__name__ == "Mapping"
    backing = backing_file(d)
    assert backing is not None and str(tmp_path / "store") in backing and "cas" in backing, backing
    with pytest.raises(ValueError):
        d.setflags(write=True)
    with pytest.raises(ValueError):
        d[0, 0] = 1.0
    # The input order is a permuted copy with the same numbers.
    di = m.geodesics()
    c = m.canonical_index
    np.testing.assert_array_equal(di, d[np.ix_(c, c)])
    assert backing_file(di) is None or "cas" not in backing_file(di)
    assert np.allclose(di, di.T) and np.all(np.diag(di) == 0)
    assert m.geodesic_diameter() == float(d[np.isfinite(d)].max())
    # The view outlives the Mesh: the mapping is the array's base.
    del m
    assert float(d.sum()) > 0
    # A canonical mesh's arrays are views in its own order.
    mc = cycomatch.Mesh.load(collection / "off" / "synth_01.off", cache=tmp_path / "store").canonical()
    np.testing.assert_array_equal(mc.canonical_index, np.arange(mc.n_vertices))
    dc = mc.geodesics()
    assert not dc.flags.writeable and "cas" in (backing_file(dc) or "")


def test_eigenbasis(collection, tmp_path):
    m = cycomatch.Mesh.load(collection / "off" / "synth_02.off", cache=tmp_path / "store")
    values, vectors, mass = m.eigenbasis(30)
    assert values.shape == (30,) and vectors.shape == (642, 30) and mass.shape == (642,)
    assert np.all(np.diff(values) >= 0) and abs(values[0]) < 1e-8
    gram = vectors.T @ (mass[:, None] * vectors)
    np.testing.assert_allclose(gram, np.eye(30), atol=1e-9)
    e = m.eigenbasis(30, order="canonical")
    for a in (e.values, e.vectors, e.mass):
        assert not a.flags.writeable and "cas" in (backing_file(a) or "")
    c = m.canonical_index
    np.testing.assert_array_equal(vectors, e.vectors[c])
    np.testing.assert_array_equal(mass, e.mass[c])
    np.testing.assert_array_equal(values, e.values)
    # The vectors view is the stored column-major [k, n] blob: Fortran order, no copy.
    assert e.vectors.flags.f_contiguous
    with pytest.raises(cycomatch.ConfigError, match="nope"):
        m.eigenbasis(30, overrides={"eigenbasis.nope": 1})


def test_shot(collection, tmp_path):
    m = cycomatch.Mesh.load(collection / "off" / "synth_00.off", cache=tmp_path / "store")
    s = m.shot()
    assert s.shape == (642, 352) and s.dtype == np.float32
    sc = m.shot(order="canonical")
    assert not sc.flags.writeable
    np.testing.assert_array_equal(s, sc[m.canonical_index])


def test_the_store_is_the_cli_store(collection, tmp_path, cycomatch_bin):
    from conftest import run_cli
    import json

    m = cycomatch.Mesh.load(collection / "off" / "synth_00.off", cache=tmp_path / "store")
    m.geodesics()
    listing = run_cli(cycomatch_bin, "cache", "ls", "--store", tmp_path / "store", "--json")
    assert "geodesics/synth_00" in json.dumps(json.loads(listing.stdout))
