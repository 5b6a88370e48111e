"""One short lockstep trial end to end over the bus: `fmrc run cart-clearing` with the runner, the
partner, the clearance monitor and the reference controller as processes; and the reference
controller against a runner whose START reply is lost."""

from __future__ import annotations

import json
import subprocess
import sys

from fmrc.bus import free_tcp_endpoint
from fmrc.domains.cart_clearing.checker import check_trial
from fmrc.domains.cart_clearing.score import score_trial


def test_reference_controller_clears_a_cart_with_a_partner(tmp_path):
    conf = {"version": 0, "problem_domain": "cart_clearing", "number_trials": 1, "time_limit_bounds": [60, 60],
            "carts_bounds": [1, 1], "rows_bounds": [2, 2], "cols_bounds": [3, 3], "fill_bounds": [0.5, 0.5],
            "object_cells_bounds": [1, 2], "priority_levels_bounds": [2, 2], "partner_strategies": ["random"],
            "arrival_variants": ["on_ready"], "grasp_failure_bounds": [0.5, 0.5], "grasp_max_attempts_bounds": [2, 2],
            "perception_delay_bounds": [0.2, 0.2], "bin_signal_delay_bounds": [0.3, 0.3],
            "travel_time_bounds": [0.5, 0.5]}
    (tmp_path / "conf.json").write_text(json.dumps(conf))
    results = tmp_path / "results.json"
    proc = subprocess.run(
        [sys.executable, "-m", "fmrc", "run", "cart-clearing", "--trialconf", str(tmp_path / "conf.json"),
         "--clock", "lockstep", "--seed", "5", "--controller", "reference", "--results", str(results),
         "--listen", free_tcp_endpoint()],
        capture_output=True, text=True, timeout=170)
    assert proc.returncode == 0, proc.stderr[-2000:]
    trial = json.loads(results.read_text())["trials"][0]
    logs = tmp_path / "results.logs"
    assert trial["end_reason"] == "all_carts", (trial["end_reason"], (logs / "controller.log").read_text()[-2000:])
    assert trial["monitor"] is not None and trial["monitor"]["steps"] >= trial["steps"] - 1
    assert len(trial["occupied"]) == trial["steps"]  # the partner answered every state
    s = score_trial(trial)
    assert s["infractions"] == 0 and s["carts_counted"] == 1, s["cart_outcomes"]
    verdicts = check_trial(trial)
    assert all(v["holds"] for v in verdicts["guarantees"].values()), verdicts
    assert verdicts["assumptions"]["partner_fairness"]["holds"]
    assert "carts counted" in proc.stdout or "counted" in proc.stdout


def test_a_lost_start_reply_neither_kills_the_reference_controller_nor_leaves_it_waiting(router, bus_factory,
                                                                                         tmp_path):
    """START's reply comes after the controller's 5 s timeout and the trial did not begin (no state
    follows): the controller, in its own process, lives on and asks START again (once, the lost
    reply's BusError killed it)."""
    import time

    import msgspec

    from fmrc.domains.cart_clearing import protocol as P
    from fmrc.domains.cart_clearing.generator import draw_instance
    from fmrc.domains.cart_clearing.instance import TrialsConfig
    from fmrc.launch import stop_process
    from fmrc.msgs import Mode, ModeReply, ModeRequest, ProblemInstanceJSON, Time

    from ..conftest import start
    from ..test_bus import wait_until
    from .test_session import SMALL

    inst = draw_instance(TrialsConfig.from_json(SMALL), 3)
    runner = bus_factory("fake_cart_runner")
    instance_pub = runner.publisher(P.INSTANCE, latched=True)
    starts: list[float] = []

    def on_mode(req: ModeRequest) -> ModeReply:
        if req.mode != Mode.START:
            return ModeReply(False)
        starts.append(time.monotonic())
        if len(starts) == 1:
            time.sleep(6.0)  # after the controller's 5 s timeout; and no state ever comes
        return ModeReply(False)

    runner.serve(P.MODE, ModeRequest, on_mode)
    instance_pub.put(ProblemInstanceJSON(Time(1, 0), msgspec.json.encode(inst.public()).decode()))
    log = tmp_path / "controller.log"
    controller = start([sys.executable, "-m", "fmrc.controllers.cart_clearing.reference", "--connect", router,
                        "--trials", "1"], log)
    try:
        assert wait_until(lambda: len(starts) >= 2, timeout=60), log.read_text()[-2000:]
        assert controller.poll() is None, log.read_text()[-2000:]
        assert starts[1] - starts[0] >= 5.0  # asked again only after waiting for a state in vain
        assert "waiting for the trial's first state" in log.read_text()
    finally:
        stop_process(controller, grace=2)


def test_a_runner_that_dies_mid_trial_ends_the_controller_within_a_bound(router, bus_factory, tmp_path):
    """The SDK's client (fmrc.domains.cart_clearing.client) answers the trial's first state, then
    hears nothing more and its READY pings go unanswered: the controller process ends by itself
    (code 0) instead of waiting for ever."""
    import time

    import msgspec

    from fmrc.domains.cart_clearing import protocol as P
    from fmrc.domains.cart_clearing.generator import draw_instance
    from fmrc.domains.cart_clearing.instance import TrialsConfig
    from fmrc.domains.cart_clearing.messages import Float64MultiArray, JointState
    from fmrc.launch import stop_process
    from fmrc.msgs import Header, Mode, ModeReply, ModeRequest, ProblemInstanceJSON, Time

    from ..conftest import start
    from ..test_bus import wait_until
    from .test_session import SMALL

    inst = draw_instance(TrialsConfig.from_json(SMALL), 3)
    runner = bus_factory("fake_cart_runner")
    instance_pub = runner.publisher(P.INSTANCE, latched=True)
    states = runner.publisher(P.JOINT_STATES)
    commands: list[Float64MultiArray] = []
    runner.subscribe(P.COMMANDS, Float64MultiArray, commands.append)

    def on_mode(req: ModeRequest) -> ModeReply:
        if req.mode == Mode.START:
            q = [0.0, -0.5, 0.0, -2.0, 0.0, 1.6, 0.8]
            states.put(JointState(Header(Time(2, 0)), [f"joint{i}" for i in range(1, 8)], q, [0.0] * 7))
        return ModeReply(req.mode == Mode.START)

    runner.serve(P.MODE, ModeRequest, on_mode)
    instance_pub.put(ProblemInstanceJSON(Time(1, 0), msgspec.json.encode(inst.public()).decode()))
    log = tmp_path / "controller.log"
    controller = start([sys.executable, "tests/cart_clearing/scripted.py", "--connect", router], log)
    try:
        assert wait_until(lambda: commands, timeout=60), log.read_text()[-2000:]
        runner.close()  # the runner dies: no more states, no answers
        died = time.monotonic()
        assert controller.wait(timeout=60) == 0, log.read_text()[-2000:]
        print(f"\nthe controller ended {time.monotonic() - died:.1f} s after its runner")
        assert "the runner is gone" in log.read_text()
    finally:
        stop_process(controller, grace=2)
