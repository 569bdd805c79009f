"""Fixtures of the cycomatch pytest suite.

The suite compares the module with the ``cycomatch`` binary: its path is ``CYCOMATCH_BIN``
(``.ci/run`` sets it to ``target/release/cycomatch``), else ``target/release/cycomatch`` of this
workspace when it exists. Tests that need the binary are skipped with a message when it is
absent, except under CI (``CI`` set), where that is a failure.
"""

import os
import pathlib
import subprocess

import pytest

REPO = pathlib.Path(__file__).resolve().parents[2]


def _binary():
    env = os.environ.get("CYCOMATCH_BIN")
    if env:
        return pathlib.Path(env)
    for target in (os.environ.get("CARGO_TARGET_DIR"), REPO / "target"):
        if target:
            p = pathlib.Path(target) / "release" / "cycomatch"
            if p.is_file():
                return p
    return None


@pytest.fixture(scope="session")
def cycomatch_bin():
    p = _binary()
    if p is None or not p.is_file():
        message = (
            f"the cycomatch binary is needed (CYCOMATCH_BIN={os.environ.get('CYCOMATCH_BIN')!r}; "
            "build it with `cargo build --release` or set CYCOMATCH_BIN)"
        )
        if os.environ.get("CI"):
            pytest.fail(message)
        pytest.skip(message)
    return p


@pytest.fixture(autouse=True)
def _no_store_from_environment(monkeypatch):
    # Every test names its store; CYCOMATCH_CACHE would override that, in the module as in the
    # binary.
    monkeypatch.delenv("CYCOMATCH_CACHE", raising=False)
    monkeypatch.delenv("CYCOMATCH_CACHE_OVERLAY", raising=False)
    monkeypatch.delenv("CYCOMATCH_CACHE_READ_ONLY", raising=False)


def run_cli(binary, *args, cwd=None, check=True):
    """The binary's CompletedProcess (text), with no store from the environment."""
    env = {k: v for k, v in os.environ.items() if not k.startswith("CYCOMATCH_CACHE")}
    p = subprocess.run(
        [str(binary), *map(str, args)], cwd=cwd, env=env, capture_output=True, text=True
    )
    if check and p.returncode != 0:
        raise AssertionError(f"cycomatch {' '.join(map(str, args))} failed:\n{p.stderr}")
    return p


@pytest.fixture(scope="session")
def collection(cycomatch_bin, tmp_path_factory):
    """A synthetic collection in the benchmark layout: 3 shapes of 642 vertices with exact
    ground truth (off/, corres/), vertex orders shuffled."""
    d = tmp_path_factory.mktemp("synth")
    run_cli(cycomatch_bin, "synth", "--shapes", 3, "--subdivisions", 3, "--out", d / "col")
    return d / "col"


# Small settings, as the Rust tests' SMALL_DEMO: fast, and the same on both sides.
SMALL = {"eigenbasis.k": 40, "refine.k": 40, "descriptor_fit.descriptor_k": 40}


def small_set_args():
    out = []
    for k, v in SMALL.items():
        out += ["--set", f"{k}={v}"]
    return out
