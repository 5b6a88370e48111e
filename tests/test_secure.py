"""A competition on one router: `fmrc secure init`'s files, Zenoh 1.10's enforcement of the generated
access control over TLS, and hostile teams that cannot touch another team's trials.

One module-scoped secure router (TLS on loopback, user/password, access control) serves every test."""

from __future__ import annotations

import base64
import json
import os
import signal
import stat
import subprocess
import sys
import time
from pathlib import Path

import pytest

from fmrc.bus import Bus, BusConfig, BusError, free_tcp_endpoint, wait_for_endpoint
from fmrc.config import ConfigError
from fmrc.launch import stop_process
from fmrc.msgs import ModeReply, ModeRequest
from fmrc.secure import acl
from fmrc.secure.pki import common_name
from fmrc.secure.setup import init

from .conftest import REPO, start

TEAMS = ("victim", "mallory")
ATTACKER = REPO / "tests" / "secure" / "attacker.py"


def wait_until(pred, timeout=5.0):
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if pred():
            return True
        time.sleep(0.02)
    return pred()


@pytest.fixture(scope="module")
def secure(tmp_path_factory):
    """`fmrc secure init` for two teams, and `fmrc router --zenoh-config DIR/router.json5` serving it."""
    out = tmp_path_factory.mktemp("secure")
    endpoint = "tls/" + free_tcp_endpoint().split("/", 1)[1]
    cli = subprocess.run([sys.executable, "-m", "fmrc", "secure", "init", "--teams", ",".join(TEAMS), "--endpoint",
                          endpoint, "--out", str(out / "dir")], capture_output=True, text=True, timeout=60, cwd=REPO)
    assert cli.returncode == 0, cli.stderr
    directory = out / "dir"
    log = out / "router.log"
    proc = start([sys.executable, "-m", "fmrc", "router", "--zenoh-config", str(directory / "router.json5")], log)
    assert wait_for_endpoint(endpoint, timeout=15), log.read_text()
    yield {"dir": directory, "endpoint": endpoint, "log": log}
    stop_process(proc, grace=5)


def _bus(secure, who: str, node: str, namespace: str = "") -> Bus:
    return Bus(BusConfig(config_file=str(secure["dir"] / f"{who}.json5"), namespace=namespace), node)


def test_init_writes_complete_configurations_and_keeps_secrets_private(secure):
    from fmrc.bus.config import TRANSPORT_DEFAULTS
    from fmrc.secure.setup import TRANSPORT

    d = secure["dir"]
    for name in ("ca.key", "router.key", "credentials.txt", "router.json5", "organiser.json5", *(f"{t}.json5" for t in TEAMS)):
        assert stat.S_IMODE(os.stat(d / name).st_mode) == 0o600, name
    assert stat.S_IMODE(os.stat(d).st_mode) == 0o700
    assert common_name((d / "router.pem").read_bytes()) == "127.0.0.1"
    users = dict(line.split(":", 1) for line in (d / "credentials.txt").read_text().split())
    assert set(users) == {"organiser", *TEAMS} and len(set(users.values())) == 3
    team = json.loads((d / "victim.json5").read_text().split("\n", 2)[2])
    assert team["mode"] == "client" and team["connect"]["endpoints"] == [secure["endpoint"]]
    assert team["transport"]["auth"]["usrpwd"] == {"user": "victim", "password": users["victim"]}
    assert "root_ca_certificate_base64" in team["transport"]["link"]["tls"]  # self-contained: any binding, any machine
    assert "access_control" not in team and users["mallory"] not in (d / "victim.json5").read_text()
    flat = {"transport/link/tx/lease": TRANSPORT["link"]["tx"]["lease"],
            "transport/link/tx/keep_alive": TRANSPORT["link"]["tx"]["keep_alive"],
            "transport/link/tx/queue/congestion_control/block/wait_before_close":
                TRANSPORT["link"]["tx"]["queue"]["congestion_control"]["block"]["wait_before_close"]}
    assert flat == TRANSPORT_DEFAULTS


@pytest.mark.parametrize("endpoint, teams, message", [
    ("tcp/10.0.0.1:7447", ["t1"], "plain tcp/ is for loopback only"),
    ("tls/10.0.0.1", ["t1"], "expected tls/HOST:PORT"),
    ("tls/10.0.0.1:7447", ["organiser"], "reserved"),
    ("tls/10.0.0.1:7447", ["a/b"], "team name 'a/b'"),
    ("tls/10.0.0.1:7447", ["t1", "t1"], "named twice"),
])
def test_init_refuses_bad_arguments(tmp_path, endpoint, teams, message):
    with pytest.raises(ConfigError, match=message):
        init(tmp_path / "d", teams, endpoint)


def test_access_control_comes_from_the_protocol_tables():
    from fmrc.domains import registry

    protocols = [d.protocol for d in registry.domains()]
    keys = acl.team_keys("t1", protocols)
    assert {"t1/input", "t1/dynamaestro/lasso", "t1/ego/mobile_base/commands/velocity"} <= set(keys["put"])
    assert "t1/state" not in keys["put"] and "t1/clock" not in keys["put"]
    assert "t1/dubins_traffic_eagents/commands" not in keys["put"]  # the hosted e-agents' (organiser only)
    assert {"t1/state", "t1/dynamaestro/probleminstance_JSON", "t1/clock", "t1/ego/odom"} <= set(keys["subscribe"])
    assert "t1/gazebo/model_states" not in keys["subscribe"]  # ground truth: organiser only
    assert not [k for k in keys["subscribe"] if k.endswith("/odom") and k != "t1/ego/odom"]
    assert set(keys["call"]) == {"t1/dynamaestro/mode", "t1/dubins_traffic_maestro/mode",  # not organiser/mode
                                 "t1/cart_clearing_runner/mode", "t1/cart_station/ready", "t1/cart_station/done",
                                 "t1/end_effector/grasp", "t1/end_effector/release"}  # not partner/take
    assert "dynamaestro" in acl.reserved_node_names(protocols)
    rules = acl.access_control(["t1"], protocols)
    assert rules["default_permission"] == "deny"
    team_rules = [r for r in rules["rules"] if r["id"].startswith("t1_")]
    assert all(k.startswith(("t1/", "fmrc/nodes/t1/")) for r in team_rules for k in r["key_exprs"])
    assert not [r for r in team_rules if r["permission"] == "allow" and "ingress" in r["flows"]
                and {"declare_queryable", "declare_liveliness_subscriber"} & set(r["messages"])]


def test_the_router_enforces_it(secure):
    """What Zenoh 1.10.2 does with the generated rules, each seen from the organiser's side."""
    org = _bus(secure, "organiser", "dynamaestro", "victim")
    team = _bus(secure, "victim", "ctl", "victim")
    other = _bus(secure, "mallory", "mallory/ctl")  # its token: fmrc/nodes/mallory/ctl/...
    spy = _bus(secure, "mallory", "spy")  # a token outside its namespace: denied
    try:
        got: dict[str, list[bytes]] = {}

        def rec(name):
            return lambda data: got.setdefault(name, []).append(data)

        for key in ("input", "state", "clock"):
            org.subscribe_raw(key, rec(f"org:{key}"))
        org.serve("dynamaestro/mode", ModeRequest, lambda r: ModeReply(True))
        org.serve("dynamaestro/organiser/mode", ModeRequest, lambda r: ModeReply(True))
        state = org.publisher("state", latched=True)
        summary = org.publisher("dynamaestro/trial_summary")  # the organiser's: no team receives it
        team.subscribe_raw("state", rec("team:state"))
        spy.subscribe_raw("victim/state", rec("spy:victim/state"))
        spy._session.declare_subscriber("victim/**", lambda s: rec("spy:victim/**")(b""))
        team._session.declare_subscriber("victim/**", lambda s: rec("team:victim/**")(s.payload.to_bytes()))  # wider than allowed
        time.sleep(0.5)
        state.put_bytes(b'{"s":1}')
        summary.put_bytes(b'{"summary":1}')
        team.publisher("input").put_bytes(b'{"own":1}')
        team.publisher("state").put_bytes(b'{"fake":1}')  # a runner key
        other.publisher("victim/input").put_bytes(b'{"foreign":1}')  # another team's input
        assert wait_until(lambda: "org:input" in got and "team:state" in got)
        time.sleep(0.5)
        assert got["org:input"] == [b'{"own":1}']
        assert b'{"s":1}' in got["team:state"]  # (a session also hears its own puts, locally)
        assert got["org:state"] == [b'{"s":1}']  # the fake state never reached the organiser
        assert "spy:victim/state" not in got and "spy:victim/**" not in got
        # Zenoh 1.10.2: the router denies the wide subscription itself, but a session hands what it receives
        # for its allowed subscriptions to every local subscriber that matches: the egress rules are what
        # keep every other key (here the organiser's summary) from the team
        assert sorted(got["team:victim/**"]) == [b'{"fake":1}', b'{"own":1}', b'{"s":1}']
        assert team.call("dynamaestro/mode", ModeRequest(4), ModeReply, timeout=2).result is True
        with pytest.raises(BusError, match="no answer"):
            team.call("dynamaestro/organiser/mode", ModeRequest(0), ModeReply, timeout=0.5)
        with pytest.raises(BusError, match="no answer"):
            other.call("victim/dynamaestro/mode", ModeRequest(4), ModeReply, timeout=0.5)
        assert team.get_latched("state", dict, timeout=1) == {"s": 1}
        assert spy.get_latched("victim/state", dict, timeout=0.5) is None
        # a team's queryable and liveliness token do not reach the organiser
        other.serve("victim/dynamaestro/mode", ModeRequest, lambda r: ModeReply(False))
        fake_runner = _bus(secure, "mallory", "dynamaestro", "mallory")
        time.sleep(0.3)
        replies = [org.call("dynamaestro/mode", ModeRequest(4), ModeReply, timeout=1).result for _ in range(3)]
        assert replies == [True] * 3
        nodes = org.alive_nodes()
        assert any(n.startswith("mallory/ctl/") for n in nodes), nodes
        assert not [n for n in nodes if n.startswith(("mallory/dynamaestro/", "spy/"))], nodes
        fake_runner.close()
    finally:
        for bus in (org, team, other, spy):
            bus.close()


def test_a_team_without_the_right_credentials_is_refused_and_both_sides_say_so(secure, tmp_path):
    good = (secure["dir"] / "victim.json5").read_text()
    wrong_password = tmp_path / "wrong.json5"
    password = json.loads(good.split("\n", 2)[2])["transport"]["auth"]["usrpwd"]["password"]
    wrong_password.write_text(good.replace(password, "guessed"))
    out = subprocess.run([sys.executable, "-m", "fmrc", "nodes", "--zenoh-config", str(wrong_password)],
                         capture_output=True, text=True, timeout=60, cwd=REPO)
    assert out.returncode == 2 and "cannot join the bus" in out.stderr, out.stderr
    assert "user/password (transport/auth/usrpwd) is not the router's" in out.stderr
    assert wait_until(lambda: "Invalid password" in secure["log"].read_text(), timeout=5)
    # a client that does not trust the competition's CA does not even finish the TLS handshake
    no_ca = tmp_path / "no_ca.json5"
    conf = json.loads(good.split("\n", 2)[2])
    del conf["transport"]["link"]["tls"]
    no_ca.write_text(json.dumps(conf))
    out = subprocess.run([sys.executable, "-m", "fmrc", "nodes", "--zenoh-config", str(no_ca)],
                         capture_output=True, text=True, timeout=60, cwd=REPO)
    assert out.returncode == 2 and "certificates (transport/link/tls)" in out.stderr, out.stderr


def _session(secure, tmp_path: Path, name: str, teams: str) -> Path:
    """`fmrc run integrator-chains --teams ... --secure DIR` on the module's router: short lockstep trials
    of the honest controller, every team on the seed's instances."""
    conf = tmp_path / "short.json"
    conf.write_text(json.dumps({"version": 0, "duration_bounds": [2, 2], "unrealizable_ratio": 0}))
    results = tmp_path / f"{name}.json"
    out = subprocess.run([sys.executable, "-m", "fmrc", "run", "integrator-chains", "--teams", teams, "--secure",
                          str(secure["dir"]), "--connect", secure["endpoint"], "--controller", "honest", "--clock",
                          "lockstep", "--step-budget", "2", "--trials", "2", "--seed", "11", "--trialconf", str(conf),
                          "--results", str(results)], capture_output=True, text=True, timeout=120, cwd=REPO)
    assert out.returncode == 0, out.stderr[-3000:]
    assert "leaderboard" in out.stdout
    return results


def _untimed(path: Path) -> list[dict]:
    """What a trial's outcome is, without wall-clock fields; the trajectory's states (its stamps and its
    length follow the wall time of the decision, which the lockstep duration counts)."""
    trials = json.loads(path.read_text())["trials"]
    keep = ("problem_instance", "realizable", "end_reason", "violation_counts", "rejected_input_counts",
            "step_budget_expired", "instance_number", "seed")
    return [{**{k: t.get(k) for k in keep}, "states": [row[2:] for row in t["trajectory"]],
             "controller": t["controller"].split("/")[0]} for t in trials]


def test_a_hostile_team_changes_nothing_of_another_teams_trials(secure, tmp_path):
    alone = _session(secure, tmp_path, "alone", "victim")
    attacker = subprocess.Popen([sys.executable, str(ATTACKER), str(secure["dir"] / "mallory.json5"), "mallory",
                                 "victim"], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, cwd=REPO)
    try:
        attacked = _session(secure, tmp_path, "attacked", "victim,mallory")
        attacker.send_signal(signal.SIGINT)
        report_text, err = attacker.communicate(timeout=30)
    finally:
        stop_process(attacker)
    report = json.loads(report_text or "{}") if attacker.returncode == 0 else pytest.fail(err[-3000:])
    base, hit = _untimed(alone.with_name("alone.victim.json")), _untimed(attacked.with_name("attacked.victim.json"))
    assert len(base) == len(hit) == 2
    for b, h in zip(base, hit):
        states_b, states_h = b.pop("states"), h.pop("states")
        assert b == h  # same instance, decision, end, no violation, no rejected input, all the victim's own
        common = min(len(states_b), len(states_h))
        assert common > 10 and states_b[:common] == states_h[:common]  # no state rewritten
        assert h["controller"] == "victim"
    # what the attacker saw and what answered it
    assert report["sent"] > 0 and report["floods"] > 1000
    assert report["heard"] == {}, report["heard"]  # no other team's key, no ground truth, no wide subscription
    calls = report["calls"]
    assert calls["victim/dynamaestro/organiser/mode"] == ["no answer"]
    assert calls["victim/dynamaestro/mode"] == ["no answer"]
    assert calls["mallory/dynamaestro/organiser/mode"] == ["no answer"]
    assert "False" in calls["mallory/dynamaestro/mode"] and "True" not in calls["mallory/dynamaestro/mode"]  # RESET refused
    assert not [n for n in report["nodes"] if "dynamaestro" in n]  # it sees no token, and fakes none
    # the flood is the attacker's own trials' business: recorded there, as rejected inputs
    own = json.loads(attacked.with_name("attacked.mallory.json").read_text())["trials"]
    assert len(own) == 2 and sum(sum(t["rejected_input_counts"].values()) for t in own) > 0


def test_mutual_tls_identifies_a_team_by_its_certificate_too(tmp_path):
    """With --mtls a subject is the user name AND the certificate's common name: team1's password with
    team2's certificate joins (the CA signed it) but matches no subject, so everything it does is denied."""
    endpoint = "tls/" + free_tcp_endpoint().split("/", 1)[1]
    written = init(tmp_path / "d", ["team1", "team2"], endpoint, mtls=True)
    proc = start([sys.executable, "-m", "fmrc", "router", "--zenoh-config", str(written.router)], tmp_path / "router.log")
    assert wait_for_endpoint(endpoint, timeout=15)
    conf1 = json.loads(written.teams["team1"].read_text().split("\n", 2)[2])
    conf2 = json.loads(written.teams["team2"].read_text().split("\n", 2)[2])
    assert conf1["transport"]["link"]["tls"]["enable_mtls"] is True
    assert common_name(base64.b64decode(conf1["transport"]["link"]["tls"]["connect_certificate_base64"])) \
        == "team1"
    swapped = {**conf1, "transport": {**conf1["transport"], "link": {**conf1["transport"]["link"],
                                                                     "tls": conf2["transport"]["link"]["tls"]}}}
    (tmp_path / "swapped.json5").write_text(json.dumps(swapped))
    org = Bus(BusConfig(config_file=str(written.organiser), namespace="team1"), "dynamaestro")
    honest = Bus(BusConfig(config_file=str(written.teams["team1"]), namespace="team1"), "ctl")
    thief = Bus(BusConfig(config_file=str(tmp_path / "swapped.json5"), namespace="team1"), "ctl")
    try:
        got = []
        org.subscribe_raw("input", got.append)
        time.sleep(0.5)
        thief.publisher("input").put_bytes(b'{"thief":1}')
        honest.publisher("input").put_bytes(b'{"team1":1}')
        assert wait_until(lambda: got, timeout=5)
        time.sleep(0.3)
        assert got == [b'{"team1":1}']
        assert wait_until(lambda: "Common Name: team2" in (tmp_path / "router.log").read_text(), timeout=5)
    finally:
        for bus in (org, honest, thief):
            bus.close()
        stop_process(proc, grace=5)
