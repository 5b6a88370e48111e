"""Cart clearing over real Zenoh sessions: a whole `fmrc run cart-clearing` session with the
scripted controller really picking and placing, and a hostile controller process whose every bad
command and request is rejected and recorded while the trial still ends on time."""

from __future__ import annotations

import json
import subprocess
import sys
import textwrap
import time

import msgspec

from fmrc.bus import free_tcp_endpoint
from fmrc.domains.cart_clearing.generator import draw_instance
from fmrc.domains.cart_clearing.instance import TrialsConfig
from fmrc.launch import stop_process
from fmrc.results import load

from ..conftest import REPO, start

SMALL = {"version": 0, "problem_domain": "cart_clearing", "carts_bounds": [2, 2], "rows_bounds": [2, 3],
         "cols_bounds": [2, 3], "fill_bounds": [0.3, 0.4], "time_limit_bounds": [60, 60],
         "travel_time_bounds": [0.3, 0.3], "perception_delay_bounds": [0.2, 0.2],
         "bin_signal_delay_bounds": [0.2, 0.2], "rate_bounds": [30, 30], "queue_capacity_bounds": [2, 2],
         "perception_noise_bounds": [0.0, 0.002], "grasp_failure_bounds": [0.5, 0.5]}


def test_a_session_with_the_scripted_controller_sorts_every_cart(tmp_path):
    conf = tmp_path / "conf.json"
    conf.write_text(json.dumps({**SMALL, "number_trials": 2, "arrival_variants": ["on_ready", "rate"]}))
    results = tmp_path / "r.json"
    proc = subprocess.run(
        [sys.executable, "-m", "fmrc", "run", "cart-clearing", "--trialconf", str(conf), "--seed", "11",
         "--clock", "lockstep", "--controller", "tests.cart_clearing.scripted", "--results", str(results),
         "--listen", free_tcp_endpoint(), "--monitor-wait", "2",
         # a budget no loaded machine runs out: an expired one steps without the command, and the
         # controller's answer to that state is then judged against the next (a velocity violation)
         "--step-budget", "30"],
        cwd=REPO, capture_output=True, text=True, timeout=120)
    assert proc.returncode == 0, proc.stderr[-3000:]
    assert "cart clearing" in proc.stdout and "counted" in proc.stdout  # the per-trial table and its caption
    data = load(results)
    assert data["trialconf"]["problem_domain"] == "cart_clearing"
    trials = data["trials"]
    assert [t["end_reason"] for t in trials] == ["all_carts", "all_carts"]
    assert {t["problem_instance"]["arrival"]["variant"] for t in trials} == {"on_ready", "rate"}
    for t in trials:
        outcomes = [o for c in t["carts"] for o in c["objects"].values()]
        assert outcomes and set(outcomes) <= {"right_bin", "turned_away"}, t["carts"]
        assert "right_bin" in outcomes
        releases = [e for e in t["events"] if e["kind"] == "release"]
        assert releases and all(e["correct"] for e in releases)
        assert t["step_budget_expired"] == 0
        assert not t["violations"] and set(t["rejected_input_counts"]) <= {"stale"}
        assert t["controller"].startswith("cart_scripted_controller/")
        assert len(t["trajectory"]) == t["steps"] + 1


def test_a_controller_that_dies_ends_the_session_and_its_traceback_is_shown(tmp_path):
    """The user sees why, not only where the log is."""
    proc = subprocess.run(
        [sys.executable, "-m", "fmrc", "run", "cart-clearing", "--trialconf", str(_small_conf(tmp_path, 1)),
         "--controller", "tests.cart_clearing.crashing", "--results", str(tmp_path / "r.json"),
         "--listen", free_tcp_endpoint()],
        cwd=REPO, capture_output=True, text=True, timeout=120)
    assert proc.returncode == 1, proc.stderr[-3000:]
    assert "the controller exited (code 1)" in proc.stderr
    assert "RuntimeError: a policy bug: this controller never plays" in proc.stderr, proc.stderr[-3000:]


def _small_conf(tmp_path, trials: int):
    conf = tmp_path / "conf.json"
    conf.write_text(json.dumps({**SMALL, "number_trials": trials}))
    return conf


HOSTILE = textwrap.dedent('''
    import sys, time
    from fmrc.bus import Bus, BusConfig
    from fmrc.domains.cart_clearing import protocol as P
    from fmrc.domains.cart_clearing.messages import Empty, Float64MultiArray, JointState, TriggerReply
    from fmrc.msgs import Mode, ModeReply, ModeRequest

    ep = sys.argv[1]
    bus = Bus(BusConfig(connect=[ep]), "hostile_controller")
    other = Bus(BusConfig(connect=[ep]), "intruder")
    states = []
    bus.subscribe(P.JOINT_STATES, JointState, states.append)
    cmd = bus.publisher(P.COMMANDS)
    deadline = time.monotonic() + 60  # the runner may take a while to come up on a loaded machine
    while bus.get_latched(P.INSTANCE, object, timeout=0.5) is None and time.monotonic() < deadline:
        pass
    assert bus.call(P.MODE, ModeRequest(Mode.START), ModeReply, timeout=5).result
    deadline = time.monotonic() + 60
    while not states:
        time.sleep(0.01)
    cmd.put_bytes(b"{oops")                                   # malformed
    cmd.put_bytes(b'{"data": [null, 0, 0, 0, 0, 0, 0]}')      # NaN as JSON writes it: malformed
    cmd.put(Float64MultiArray([0.0] * 3))                       # wrong_length
    other.publisher(P.COMMANDS).put(Float64MultiArray([0.0] * 7))  # foreign
    print("grasp by intruder", other.call(P.GRASP, Empty(), TriggerReply, timeout=5).success)
    print("release", bus.call(P.RELEASE, Empty(), TriggerReply, timeout=5).success)
    print("done", bus.call(P.DONE, Empty(), TriggerReply, timeout=5).success)
    cmd.put(Float64MultiArray([1e308] * 7))                     # clipped: position and velocity limits
    seen = 0
    while time.monotonic() < deadline:                         # then answer every state with the last one
        if len(states) > seen:
            seen = len(states)
            cmd.put(Float64MultiArray(list(states[-1].position)))
        else:  # the trial's end: the latched instance is empty (None: no answer in time, ask again)
            latest = bus.get_latched(P.INSTANCE, object, timeout=2.0)
            if latest is not None and not latest["problemjson"]:
                break
        time.sleep(0.002)
    print("answered", seen)
''')


def test_a_hostile_controller_is_rejected_and_recorded_and_the_trial_ends_on_time(router, tmp_path):
    """The instance comes from an instances file (--instances: the same carts for every team)."""
    inst = draw_instance(TrialsConfig.from_json({**SMALL, "time_limit_bounds": [2, 2], "object_time": 0,
                                                     "arrival_variants": ["on_done"]}),
                         3)
    carts = tmp_path / "carts.json"
    carts.write_bytes(msgspec.json.encode({"version": 0, "problem_domain": "cart_clearing", "instances": [inst]}))
    results = tmp_path / "r.json"
    runner = start([sys.executable, "-m", "fmrc", "node", "cart-clearing-runner", "--instances", str(carts),
                    "--trials", "1", "--seed", "3", "--clock", "lockstep", "--results", str(results), "--connect", router,
                    "--step-budget", "0.5"], tmp_path / "runner.log")
    script = tmp_path / "hostile.py"
    script.write_text(HOSTILE)
    began = time.monotonic()
    try:
        hostile = subprocess.run([sys.executable, str(script), router], cwd=REPO, capture_output=True, text=True,
                                 timeout=150)
        assert runner.wait(timeout=60) == 0, (tmp_path / "runner.log").read_text()[-3000:]
    finally:
        stop_process(runner)
    assert time.monotonic() - began < 150
    assert "grasp by intruder False" in hostile.stdout, hostile.stderr[-3000:]
    assert "release False" in hostile.stdout and "done False" in hostile.stdout  # nothing held; cart not in yet
    (trial,) = load(results)["trials"]
    assert trial["problem_instance"] == json.loads(msgspec.json.encode(inst))
    assert trial["end_reason"] == "time_limit" and trial["steps"] == 40
    counts = trial["rejected_input_counts"]
    assert counts.get("malformed") == 2 and counts.get("wrong_length") == 1
    assert counts.get("foreign") == 2  # the intruder's command and its grasp request
    bad = next(r for r in trial["rejected_inputs"] if r["reason"] == "malformed")
    assert bad["payload"] == "{oops" and bad["sender"].startswith("hostile_controller/")
    kinds = {v["kind"] for v in trial["violations"]}
    assert kinds == {"joint_position_limit", "joint_velocity_limit"}
    assert [e["success"] for e in trial["events"] if e["kind"] in ("release", "done")] == [False, False]
