"""Issue 7 item 13: every documented way for a controller to connect to `fmrc run` works, and the
one Zenoh cannot serve (a peer that does not gossip) says why it hears nothing.

The zenoh+json example controller plays against `fmrc run integrator-chains --controller none`
as a client, as a peer with a listener of its own, and as a peer without one (both gossip, Zenoh's
default).  A Zenoh router does not forward between peers: a peer only hears the peers it links
to itself, and without gossip it never learns where the runner listens.
"""

from __future__ import annotations

import json
import re
import subprocess
import sys

import pytest

from fmrc.bus import free_tcp_endpoint, wait_for_endpoint
from fmrc.launch import stop_process

from .conftest import REPO, start

EXAMPLE = str(REPO / "fmrc" / "controllers" / "example_zenoh_json.py")

MODES = {
    "client": ["--mode", "client"],
    "peer with gossip and a listener": ["--mode", "peer", "--listen", "tcp/127.0.0.1:0"],
    "peer with gossip, no listener": ["--mode", "peer"],
}


MUTE_PEER_WITH_TOKEN = """
import os, time, zenoh
conf = zenoh.Config()
conf.insert_json5("mode", '"peer"')
conf.insert_json5("connect/endpoints", '["%s"]')
conf.insert_json5("scouting/multicast/enabled", "false")
conf.insert_json5("scouting/gossip/enabled", "false")
session = zenoh.open(conf)
token = session.liveliness().declare_token(f"fmrc/nodes/mute_controller/{os.getpid()}@host")
time.sleep(7)
token.undeclare()
session.close()
"""


def _example(hub: str, argv: list[str], trials: int) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, EXAMPLE, "--connect", hub, "--trials", str(trials), *argv],
                          capture_output=True, text=True, timeout=90, cwd=REPO)


@pytest.mark.long
def test_the_example_controller_plays_in_every_documented_mode(tmp_path):
    conf = tmp_path / "conf.json"
    conf.write_text(json.dumps({"version": 0, "duration_bounds": [1, 2]}))
    hub, results = free_tcp_endpoint(), tmp_path / "results.json"
    run = start([sys.executable, "-m", "fmrc", "run", "integrator-chains", "--controller", "none",
                 "--trials", str(2 * len(MODES)), "--trialconf", str(conf), "--listen", hub,
                 "--results", str(results)], tmp_path / "run.log")
    try:
        assert wait_for_endpoint(hub, timeout=30), (tmp_path / "run.log").read_text()
        # the one way that cannot work: it must say why (before the others end the session); it
        # waits as long as the mute peer below lives, for `fmrc run` to see both out of its reach
        mute_log = tmp_path / "mute.log"
        mute = start([sys.executable, EXAMPLE, "--connect", hub, "--trials", "1", "--mode", "peer", "--no-gossip",
                      "--wait", "8"], mute_log)
        try:
            # one that declares its liveliness token: `fmrc run` names it as out of reach, and why
            token = subprocess.run([sys.executable, "-c", MUTE_PEER_WITH_TOKEN % hub], capture_output=True,
                                   text=True, timeout=60, cwd=REPO)
            assert token.returncode == 0, token.stderr
            assert mute.wait(timeout=60) == 0, mute_log.read_text()
        finally:
            stop_process(mute, grace=5)
        assert "played 0 trials" in mute_log.read_text(), mute_log.read_text()
        assert "does not gossip" in mute_log.read_text() and "--mode client" in mute_log.read_text()
        log = (tmp_path / "run.log").read_text()
        assert "mute_controller/" in log and "does not gossip" in log, log
        # named once each: the example run without gossip above and the mute peer, nobody else (never
        # the runner, the router or fmrc run's own views)
        assert _out_of_reach(log) == ["example_zenoh_json", "mute_controller"], log
        for name, argv in MODES.items():
            out = _example(hub, argv, trials=2)
            assert out.returncode == 0 and "played 2 trials" in out.stderr, f"{name}: {out.stderr}"
        assert run.wait(timeout=60) == 0, (tmp_path / "run.log").read_text()
        assert _out_of_reach((tmp_path / "run.log").read_text()) == ["example_zenoh_json", "mute_controller"]
    finally:
        stop_process(run, grace=5)
    trials = json.loads(results.read_text())["trials"]
    assert len(trials) == 2 * len(MODES)
    # every trial was decided by the example (it always attempts: a non-empty first input)
    assert all(t.get("realizable") is True for t in trials), [t.get("realizable") for t in trials]


def _out_of_reach(log: str) -> list[str]:
    """The nodes that `fmrc run` named as on the router but out of the session's reach."""
    return sorted(re.findall(r"(\S+)/\d+@\S+ is on the router but out of the session's reach", log))
