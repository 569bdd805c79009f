"""Ctrl-C during a run: KeyboardInterrupt, soon, and a store that `cache verify` accepts."""

import json
import os
import signal
import subprocess
import sys
import textwrap
import time

import cycomatch  # noqa: F401  (the child imports it too)
from conftest import run_cli


def test_sigint_mid_run_leaves_a_valid_store(cycomatch_bin, tmp_path):
    store = tmp_path / "store"
    p = tmp_path / "p.toml"
    # Large enough to be mid-run when the signal comes: 6 shapes of 2562 vertices.
    p.write_text(
        'name = "interrupted"\n[collection]\nsynthetic = { shapes = 6, seed = 2, subdivisions = 4 }\n'
        f'[cache]\ndir = "{store}"\n[eigenbasis]\nk = 60\n[refine]\nk = 60\n'
        "[descriptor_fit]\ndescriptor_k = 60\n[run]\nworkers = 2\n"
    )
    child = textwrap.dedent(
        f"""
        import signal, sys, cycomatch
        # Ctrl-C raises KeyboardInterrupt, as in an interactive session. A process started in
        # the background of a non-interactive shell (`cmd &`, as CI may start this suite)
        # inherits SIGINT ignored, and Python then installs no handler for it.
        signal.signal(signal.SIGINT, signal.default_int_handler)
        pl = cycomatch.Pipeline.load({str(p)!r})
        print("running", flush=True)
        try:
            pl.run(progress=False)
        except KeyboardInterrupt:
            print("interrupted", flush=True)
            raise
        print("finished", flush=True)
        """
    )
    env = {k: v for k, v in os.environ.items() if not k.startswith("CYCOMATCH_CACHE")}
    proc = subprocess.Popen(
        [sys.executable, "-c", child], stdout=subprocess.PIPE, stderr=subprocess.PIPE,
        text=True, env=env,
    )
    assert proc.stdout.readline().strip() == "running"
    # Wait until the run has stored something, then interrupt it.
    def stored_something():
        ac = store / "ac"
        return ac.exists() and any(f.is_file() for f in ac.rglob("*"))

    deadline = time.time() + 120
    while time.time() < deadline and not stored_something() and proc.poll() is None:
        time.sleep(0.05)
    time.sleep(0.3)
    assert proc.poll() is None, "the run ended before it could be interrupted: " + proc.stderr.read()
    sent = time.time()
    proc.send_signal(signal.SIGINT)
    out, err = proc.communicate(timeout=120)
    waited = time.time() - sent
    assert "interrupted" in out and "finished" not in out, (out, err)
    assert proc.returncode != 0 and "KeyboardInterrupt" in err, err
    assert waited < 60, f"{waited:.1f} s from SIGINT to exit"

    verify = run_cli(cycomatch_bin, "cache", "verify", "--store", store, "--json", check=False)
    assert verify.returncode == 0, verify.stdout + verify.stderr

    # Part of the run is stored, not all of it; the next run finishes from there.
    status = json.loads(run_cli(cycomatch_bin, "status", p, "--json").stdout)
    text = json.dumps(status)
    assert '"fresh"' in text.lower() and '"stale"' in text.lower(), text[:2000]
    done = json.loads(run_cli(cycomatch_bin, "run", p, "--json", "--quiet").stdout)
    assert sum(s["cached"] for s in done["stages"].values()) > 0
