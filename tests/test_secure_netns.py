"""Two machines on this one: network namespaces joined by a veth pair (needs root and `ip`).

The router and the runner live in one namespace, the team's controller in another; they meet over
mutual TLS, with user/password authentication and access control on.  A controller with the wrong
password is refused (both sides say so); a link that drops mid-trial (the veth brought down) ends
that trial as controller_lost, and the session goes on with the team's next connection."""

from __future__ import annotations

import json
import os
import secrets
import shutil
import subprocess
import sys
import time

import pytest

from fmrc.launch import stop_process

from .conftest import REPO, start


def _ip(*args: str, check: bool = True) -> subprocess.CompletedProcess:
    return subprocess.run(["ip", *args], capture_output=True, text=True, timeout=30, check=check)


@pytest.fixture
def machines():
    """Two namespaces ("router" and "team") with unique names and a /30 between them, deleted afterwards."""
    if shutil.which("ip") is None:
        pytest.skip("needs iproute2's `ip` to make network namespaces")
    if os.geteuid() != 0:
        pytest.skip("network namespaces need root (CAP_NET_ADMIN); run as root to play across two 'machines'")
    tag = secrets.token_hex(3)
    router, team = f"fmrc-{tag}-r", f"fmrc-{tag}-t"
    made = []
    try:
        probe = _ip("netns", "add", router, check=False)
        if probe.returncode != 0:
            pytest.skip(f"cannot create a network namespace here: {probe.stderr.strip()}")
        made.append(router)
        _ip("netns", "add", team)
        made.append(team)
        subnet = f"10.{secrets.randbelow(150) + 100}.{secrets.randbelow(250) + 1}"
        veth_r, veth_t = f"vr{tag}", f"vt{tag}"
        _ip("link", "add", veth_r, "type", "veth", "peer", "name", veth_t)
        _ip("link", "set", veth_r, "netns", router)
        _ip("link", "set", veth_t, "netns", team)
        for ns, dev, addr in ((router, veth_r, f"{subnet}.1/30"), (team, veth_t, f"{subnet}.2/30")):
            _ip("-n", ns, "addr", "add", addr, "dev", dev)
            _ip("-n", ns, "link", "set", dev, "up")
            _ip("-n", ns, "link", "set", "lo", "up")
        yield {"router": router, "team": team, "router_ip": f"{subnet}.1", "veth": veth_r}
    finally:
        for ns in made:  # deleting a namespace deletes its end of the veth, and so the pair
            _ip("netns", "del", ns, check=False)


def _in(ns: str, argv: list[str]) -> list[str]:
    return ["ip", "netns", "exec", ns, *argv]


def _wait_for(path, text: str, timeout: float) -> bool:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if path.exists() and text in path.read_text(errors="replace"):
            return True
        time.sleep(0.1)
    return False


def test_trials_across_two_machines_over_mutual_tls_with_a_refused_team_and_a_dropped_link(machines, tmp_path):
    endpoint = f"tls/{machines['router_ip']}:7447"
    d = tmp_path / "secure"
    init = subprocess.run([sys.executable, "-m", "fmrc", "secure", "init", "--teams", "team1", "--endpoint", endpoint,
                           "--mtls", "--out", str(d)], capture_output=True, text=True, timeout=60, cwd=REPO)
    assert init.returncode == 0, init.stderr
    conf = tmp_path / "trials.json"
    conf.write_text(json.dumps({"version": 0, "duration_bounds": [5, 5], "unrealizable_ratio": 0}))
    results = tmp_path / "r.json"
    session = subprocess.Popen(_in(machines["router"], [
        sys.executable, "-m", "fmrc", "run", "integrator-chains", "--teams", "team1", "--secure", str(d),
        "--controller", "none", "--no-rt-priority", "--trials", "2", "--seed", "5", "--trialconf", str(conf),
        "--start-timeout", "40", "--results", str(results)]), stdout=subprocess.PIPE, stderr=subprocess.PIPE,
        text=True, cwd=REPO)
    logs = tmp_path / "r.logs"
    controllers = []
    try:
        assert _wait_for(logs / "dynamaestro-team1.log", "dynamaestro ready", 60), "the runner did not start"
        # the wrong password, from the team's machine: refused, and said on both sides
        team_conf = (d / "team1.json5").read_text()
        password = json.loads(team_conf.split("\n", 2)[2])["transport"]["auth"]["usrpwd"]["password"]
        (tmp_path / "wrong.json5").write_text(team_conf.replace(password, "guessed"))
        refused = subprocess.run(_in(machines["team"], [sys.executable, "-m", "fmrc", "nodes", "--zenoh-config",
                                                        str(tmp_path / "wrong.json5")]),
                                 capture_output=True, text=True, timeout=60, cwd=REPO)
        assert refused.returncode == 2 and "is not the router's" in refused.stderr, refused.stderr
        assert _wait_for(logs / "router.log", "Invalid password", 10)
        # the team's controller, on its own machine, with its own file only
        ctl = [sys.executable, "-m", "fmrc.controllers.integrator_chains.honest", "--zenoh-config",
               str(d / "team1.json5"), "--namespace", "team1"]
        controllers.append(start(_in(machines["team"], ctl), tmp_path / "controller0.log"))
        assert _wait_for(logs / "dynamaestro-team1.log", "trial 0 started by controller team1/", 60)
        assert _wait_for(logs / "router.log", "Common Name: team1", 5)  # mutual TLS: the team's certificate
        time.sleep(1.0)
        _ip("-n", machines["router"], "link", "set", machines["veth"], "down")  # the cable is pulled
        assert _wait_for(logs / "dynamaestro-team1.log", "trial 0 ended: controller_lost", 15)
        _ip("-n", machines["router"], "link", "set", machines["veth"], "up")
        stop_process(controllers[0], grace=2)  # the team starts its controller again
        controllers.append(start(_in(machines["team"], ctl), tmp_path / "controller1.log"))
        out, err = session.communicate(timeout=90)
    finally:
        for proc in controllers:
            stop_process(proc, grace=2)
        if session.poll() is None:
            stop_process(session, grace=5)
    assert session.returncode == 0, err[-3000:]
    trials = json.loads((tmp_path / "r.team1.json").read_text())["trials"]
    assert [t["end_reason"] for t in trials] == ["controller_lost", "duration"], [t["end_reason"] for t in trials]
    assert trials[0]["controller"] != trials[1]["controller"] and trials[1]["steps"] > 0
