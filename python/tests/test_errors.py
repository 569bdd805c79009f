"""Bad input raises the right exception, with the command line's message (file, line, key)."""

import numpy as np
import pytest

import cycomatch
from conftest import run_cli


def cli_error(binary, *args, cwd=None):
    p = run_cli(binary, *args, cwd=cwd, check=False)
    assert p.returncode != 0
    line = [l for l in p.stderr.splitlines() if l.startswith("error: ")]
    assert line, p.stderr
    return p.stderr[p.stderr.index("error: ") + len("error: ") :].rstrip("\n")


def test_missing_file(tmp_path, cycomatch_bin):
    path = tmp_path / "nope.off"
    with pytest.raises(cycomatch.MissingFileError) as e:
        cycomatch.Mesh.load(path)
    assert isinstance(e.value, FileNotFoundError) and isinstance(e.value, cycomatch.CycomatchError)
    assert str(path) in str(e.value)
    assert str(e.value) == cli_error(cycomatch_bin, "inspect", path)


def test_bad_line_names_file_and_line(tmp_path, cycomatch_bin):
    path = tmp_path / "bad.off"
    path.write_text("OFF\n3 1 0\n0 0 0\n1 0 x\n0 1 0\n3 0 1 2\n")
    with pytest.raises(cycomatch.FormatError) as e:
        cycomatch.Mesh.load(path)
    assert isinstance(e.value, ValueError)
    assert f"{path}, line 4" in str(e.value)
    assert str(e.value) == cli_error(cycomatch_bin, "inspect", path)


def test_invalid_mesh_arrays():
    with pytest.raises(cycomatch.MeshError):
        cycomatch.Mesh(np.zeros((3, 3)), np.array([[0, 1, 7]]))
    with pytest.raises(ValueError, match=r"\(n, 3\)"):
        cycomatch.Mesh(np.zeros((3, 2)), np.array([[0, 1, 2]]))
    with pytest.raises(ValueError, match="faces"):
        cycomatch.Mesh(np.zeros((3, 3)), np.array([[0, 1, -1]]))


def test_bad_override_names_the_key(collection, tmp_path, cycomatch_bin):
    m = cycomatch.Mesh.load(collection / "off" / "synth_00.off", cache=tmp_path / "s")
    with pytest.raises(cycomatch.ConfigError) as e:
        m.geodesics(overrides={"geodesics.nope": 3})
    assert "nope" in str(e.value) and isinstance(e.value, ValueError)
    a, b = collection / "off" / "synth_00.off", collection / "off" / "synth_01.off"
    assert str(e.value) == cli_error(
        cycomatch_bin, "match", a, b, "--cache", tmp_path / "s", "--set", "geodesics.nope=3"
    )
    with pytest.raises(ValueError, match="order"):
        m.geodesics(order="sideways")
