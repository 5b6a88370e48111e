"""The runner as its own process on a real bus: the protocol, and every bad input of the issue."""

from __future__ import annotations

import json
import sys
import time

import pytest

from fmrc.bus import BusError
from fmrc.domains.integrator_chains.messages import Vector, VectorStamped
from fmrc.domains.integrator_chains.protocol import INPUT, INSTANCE, LABELS, MODE, ORGANISER_MODE, STATE
from fmrc.domains.integrator_chains.runner import Mode
from fmrc.launch import stop_process
from fmrc.msgs import Header, LabelStamped, ModeReply, ModeRequest, ProblemInstanceJSON, Time
from fmrc.results import load

from ..conftest import start
from ..test_bus import wait_until


@pytest.fixture
def runner(router, tmp_path):
    """A dynamaestro process with short trials; yields (results path, endpoint)."""
    conf = tmp_path / "conf.json"
    conf.write_text(json.dumps({"version": 0, "problem_domain": "integrator_chains", "duration_bounds": [3, 3],
                                "output_dim_bounds": [2, 2], "period_bounds": [0.02, 0.02]}))
    results = tmp_path / "results.json"
    proc = start([sys.executable, "-m", "fmrc", "node", "dynamaestro", "--connect", router, "--trials", "2",
                  "--seed", "11", "--trialconf", str(conf), "--results", str(results)], tmp_path / "runner.log")
    yield results, router, proc, tmp_path / "runner.log"
    stop_process(proc, grace=5)


def mode(bus, m, key=MODE):
    return bus.call(key, ModeRequest(int(m)), ModeReply, timeout=3.0).result


def vec(point, stamp=Time(0, 0)):
    return VectorStamped(Header(stamp), Vector(point))


def test_a_trial_through_the_protocol_with_every_bad_input(runner, bus_factory):
    results, _, proc, log = runner
    ctl = bus_factory("test_controller")
    instances, states, labels = [], [], []
    ctl.subscribe(INSTANCE, ProblemInstanceJSON, instances.append)
    ctl.subscribe(STATE, VectorStamped, states.append)
    ctl.subscribe(LABELS, LabelStamped, labels.append)
    raw = ctl.publisher(INPUT)
    assert wait_until(lambda: _ready(ctl), timeout=20), log.read_text()

    raw.put(vec([0.1, 0.1]))  # before START
    time.sleep(0.3)
    assert mode(ctl, Mode.START) is True
    assert mode(ctl, Mode.START) is False
    assert wait_until(lambda: instances and states)
    problem = json.loads(instances[0].problemjson)
    assert len(problem["Y"]["H"][0]) == 2
    assert states[0].v.point == problem["Xinit"] and states[0].header.stamp == instances[0].stamp
    # late joiners read the latched instance and state
    late = bus_factory("late_joiner")
    assert late.get_latched(INSTANCE, ProblemInstanceJSON) == instances[0]

    bad_payloads = [
        b"this is not json",
        b'{"header": {"stamp": {"sec": 0, "nanosec": 0}, "frame_id": "map"}, "v": {"point": [NaN, 0]}}',
        b'{"header": {"stamp": {"sec": 0, "nanosec": 0}, "frame_id": "map"}, "v": {"point": [null, 0]}}',
        b'{"v": {"point": [0, 0]}}',
    ]
    for payload in bad_payloads:
        raw.put_bytes(payload)
    raw.put_bytes(b'{"header": {"stamp": {"sec": 0, "nanosec": 0}, "frame_id": "map"}, "v": {"point": [1e999, 0]}}')
    stamp = instances[0].stamp  # the decision answers the instance: it carries its stamp
    raw.put(vec([0.1, 0.2, 0.3], stamp))  # wrong length
    time.sleep(0.3)
    assert len(states) == 1  # none of them was a decision
    raw.put(vec([0.5, -0.5], stamp))  # the decision
    assert wait_until(lambda: len(states) > 3)
    raw.put(vec([]))  # empty mid-trial
    raw.put(vec([7.0, 0.0]))  # outside U
    assert mode(ctl, Mode.PAUSE) is False  # the organiser's command, not the controller's
    assert mode(ctl, Mode.PAUSE, ORGANISER_MODE) is True
    time.sleep(0.2)
    n_paused = len(states)
    time.sleep(0.3)
    assert len(states) == n_paused  # nothing steps while paused
    assert mode(ctl, Mode.UNPAUSE, ORGANISER_MODE) is True
    assert wait_until(lambda: states[-1].v.point == [], timeout=10)
    assert proc.poll() is None  # nothing above crashed the runner

    data = load(results)
    trial = data["trials"][0]
    assert trial["end_reason"] == "duration" and trial["realizable"] is True
    counts = trial["rejected_input_counts"]
    assert counts == {"before_start": 1, "malformed": 5, "wrong_length": 1, "empty_after_decision": 1}, counts
    assert trial["violation_counts"] == {"input_outside_U": 1}
    assert trial["violations"][0]["value"] == [7.0, 0.0]
    assert len(trial["pauses"]) == 1
    reasons = " ".join(r["detail"] for r in trial["rejected_inputs"])
    assert "malformed JSON" in reasons and "expected 2 numbers" in reasons
    assert data["seed"] == 11 and trial["seed"] == 11
    # labels carry the same stamp as the state they describe
    assert wait_until(lambda: any(lb.header.stamp == states[1].header.stamp for lb in labels))
    # each row: [sec, nsec, u1, u2, x...] with nominal stamps one period apart
    rows = trial["trajectory"]
    assert len(rows[0]) == 2 + 2 + len(problem["Xinit"])
    dt = [(b[0] - a[0]) + (b[1] - a[1]) * 1e-9 for a, b in zip(rows, rows[1:])]
    off_grid = [d for d in dt if abs(d - problem["period"]) > 1e-6]
    assert len(off_grid) == 1 and off_grid[0] > 0.3  # the grid moves only across the pause
    log_text = log.read_text()
    assert "input rejected (malformed)" in log_text and "input rejected (wrong_length)" in log_text

    # second trial: declare unrealizable; then the runner finishes and exits by itself
    assert wait_until(lambda: _ready(ctl), timeout=10)
    instances.clear()
    assert mode(ctl, Mode.START)
    assert wait_until(lambda: instances)
    raw.put(vec([], instances[0].stamp))
    proc.wait(timeout=20)
    assert proc.returncode == 0
    data = load(results)
    assert [t["end_reason"] for t in data["trials"]] == ["duration", "unrealizable"]


def test_bad_mode_requests_do_not_crash_the_runner(runner, bus_factory):
    results, _, proc, log = runner
    ctl = bus_factory("prober")
    assert wait_until(lambda: _ready(ctl), timeout=20), log.read_text()
    assert mode(ctl, 42) is False
    for m in (Mode.PAUSE, Mode.UNPAUSE, Mode.RESTART):
        assert mode(ctl, m) is False  # nothing running
    with pytest.raises(BusError, match="refused"):
        ctl.call(MODE, {"mode": "start"}, ModeReply)
    assert proc.poll() is None and _ready(ctl)


def _ready(bus) -> bool:
    try:
        return mode(bus, Mode.READY)
    except BusError:
        return False


def test_a_controller_whose_runner_dies_mid_trial_stops_within_a_bound(router, bus_factory, tmp_path):
    """ChainsClient never waits forever for a trial's end: SIGKILL the runner while a long trial is
    being flown, and the controller process (the bundled reference) exits by itself soon after."""
    conf = tmp_path / "conf.json"
    conf.write_text(json.dumps({"version": 0, "duration_bounds": [120, 120], "output_dim_bounds": [1, 1]}))
    runner = start([sys.executable, "-m", "fmrc", "node", "dynamaestro", "--connect", router, "--trials", "1",
                    "--seed", "3", "--trialconf", str(conf)], tmp_path / "runner.log")
    controller = start([sys.executable, "-m", "fmrc", "node", "ic-controller", "honest", "--connect", router],
                       tmp_path / "controller.log")
    try:
        watcher = bus_factory("test_watcher")
        states = []
        watcher.subscribe(STATE, VectorStamped, states.append)
        assert wait_until(lambda: len(states) > 5, timeout=30), (tmp_path / "runner.log").read_text()
        runner.kill()
        runner.wait(5)
        controller.wait(30)  # give_up_after (5 s) plus the pending mode calls, with room for a loaded machine
        assert controller.returncode is not None
    finally:
        stop_process(runner, grace=1)
        stop_process(controller, grace=1)


def test_the_next_trials_decision_never_runs_beside_an_act_on_the_last_trials_state(bus_factory):
    """ChainsClient: a policy still acting on a trial's last state (a slow recovery) when that trial
    ends must finish before the next trial's decide() begins; once, a recovery replaced the plan the
    next decide() had just made, and the client then crashed on the new instance's initial state."""
    import threading

    import numpy as np

    from fmrc.domains.integrator_chains.client import ChainsClient
    from fmrc.domains.integrator_chains.generator import generate_instance, trial_rng
    from fmrc.domains.integrator_chains.instance import TrialsConfig

    conf = TrialsConfig(output_dim_bounds=(1, 1), number_integrators_bounds=(1, 1))
    runner, controller = bus_factory("fake_runner"), bus_factory("controller")
    instance_pub, state_pub = runner.publisher(INSTANCE), runner.publisher(STATE)
    events: list[str] = []
    started = []
    running = [False]  # an honest runner: READY is false while a trial runs

    def on_mode(req: ModeRequest) -> ModeReply:
        if req.mode == Mode.START:
            inst = generate_instance(conf, trial_rng(5, len(started)))
            started.append(inst)
            running[0] = True
            threading.Timer(0.05, instance_pub.put, (ProblemInstanceJSON(Time(len(started), 0), inst.dumps()),)).start()
            return ModeReply(True)
        return ModeReply(req.mode == Mode.READY and not running[0])

    runner.serve(MODE, ModeRequest, on_mode)

    class SlowOnLastState:
        def decide(self, instance):
            events.append("decide")
            return True

        def act(self, x):
            if len(events) == 2 and events[-1] == "act":  # the first trial's state after its initial one
                events.append("acting")
                time.sleep(1.0)
                events.append("acted")
            else:
                events.append("act")
            return np.zeros(1)

    client = ChainsClient(controller, SlowOnLastState(), give_up_after=2.0)
    played = threading.Thread(target=client.run, args=(2,), daemon=True)
    played.start()
    assert wait_until(lambda: events[:2] == ["decide", "act"], timeout=15), events
    state_pub.put(vec([0.5], Time(1, 1)))  # acted on slowly ...
    assert wait_until(lambda: "acting" in events, timeout=10), events
    running[0] = False
    state_pub.put(vec([], Time(1, 2)))  # ... while the trial ends
    assert wait_until(lambda: events.count("decide") == 2, timeout=15), events
    # the second decide() came after the slow act had ended (the old client decided beside it)
    assert "acted" in events and events.index("acted") < len(events) - 1 - events[::-1].index("decide"), events
    running[0] = False
    state_pub.put(vec([], Time(2, 1)))
    played.join(15)
    assert not played.is_alive() and client.trials_done == 2


def test_a_lost_start_reply_and_a_lost_trial_end_neither_kill_nor_stall_the_controller(bus_factory):
    """ChainsClient on a loaded bus: START's reply comes after the call's timeout (the trial began
    all the same), and the first trial's end never arrives (the runner is READY again).  Once,
    the first killed the bundled controller and the second would have left it waiting for ever:
    either way the runner then waited for a START that never came (exit 3 after a minute)."""
    import threading

    import numpy as np

    from fmrc.domains.integrator_chains.client import ChainsClient
    from fmrc.domains.integrator_chains.generator import generate_instance, trial_rng
    from fmrc.domains.integrator_chains.instance import TrialsConfig

    conf = TrialsConfig(output_dim_bounds=(1, 1), number_integrators_bounds=(1, 1))
    runner, controller = bus_factory("fake_runner"), bus_factory("controller")
    instance_pub, state_pub = runner.publisher(INSTANCE), runner.publisher(STATE)
    decisions: list[VectorStamped] = []
    runner.subscribe(INPUT, VectorStamped, decisions.append)
    running, starts = [False], []

    def on_mode(req: ModeRequest) -> ModeReply:
        if req.mode != Mode.START:
            return ModeReply(req.mode == Mode.READY and not running[0])
        starts.append(time.monotonic())
        running[0] = True
        inst = generate_instance(conf, trial_rng(7, len(starts)))
        instance_pub.put(ProblemInstanceJSON(Time(len(starts), 0), inst.dumps()))
        if len(starts) == 1:
            time.sleep(2.5)  # the reply comes after the controller's 2 s timeout
        return ModeReply(True)

    runner.serve(MODE, ModeRequest, on_mode)

    class Attempt:
        def decide(self, instance):
            return True

        def act(self, x):
            return np.zeros(1)

    client = ChainsClient(controller, Attempt(), give_up_after=2.0)
    played = threading.Thread(target=client.run, args=(2,), daemon=True)
    played.start()
    assert wait_until(lambda: any(d.header.stamp == Time(1, 0) for d in decisions), timeout=15), decisions
    running[0] = False  # trial 1 ends, and its end (an empty state) is lost
    assert wait_until(lambda: len(starts) == 2, timeout=15), "the controller never started the next trial"
    assert wait_until(lambda: any(d.header.stamp == Time(2, 0) for d in decisions), timeout=15), decisions
    running[0] = False
    state_pub.put(vec([], Time(2, 1)))
    played.join(15)
    assert not played.is_alive() and client.trials_done == 2
    assert [d.header.stamp for d in decisions] == [Time(1, 0), Time(2, 0)]  # nothing answered twice


def test_an_initial_state_that_comes_after_the_decision_is_not_answered_again(bus_factory):
    """ChainsClient: the decision answers a trial's initial state (stamped like its instance).  On a
    loaded bus that state itself may arrive only after the decision was sent; it must not be answered
    a second time (a CI run under an attacker's flood had the runner reject that answer as `late`)."""
    import threading

    import numpy as np

    from fmrc.domains.integrator_chains.client import ChainsClient
    from fmrc.domains.integrator_chains.generator import generate_instance, trial_rng
    from fmrc.domains.integrator_chains.instance import TrialsConfig

    conf = TrialsConfig(output_dim_bounds=(1, 1), number_integrators_bounds=(1, 1))
    runner, controller = bus_factory("fake_runner"), bus_factory("controller")
    instance_pub, state_pub = runner.publisher(INSTANCE), runner.publisher(STATE)
    inputs: list[VectorStamped] = []
    runner.subscribe(INPUT, VectorStamped, inputs.append)
    started = []

    def on_mode(req: ModeRequest) -> ModeReply:
        if req.mode == Mode.START and not started:
            started.append(generate_instance(conf, trial_rng(5, 0)))
            threading.Timer(0.05, instance_pub.put, (ProblemInstanceJSON(Time(7, 0), started[0].dumps()),)).start()
            return ModeReply(True)
        return ModeReply(req.mode == Mode.READY and not started)

    runner.serve(MODE, ModeRequest, on_mode)

    class Policy:
        def decide(self, instance):
            return True

        def act(self, x):
            return np.zeros(1)

    client = ChainsClient(controller, Policy(), give_up_after=2.0)
    played = threading.Thread(target=client.run, args=(1,), daemon=True)
    played.start()
    assert wait_until(lambda: len(inputs) == 1, timeout=15)  # the decision, answering the initial state
    assert inputs[0].header.stamp == Time(7, 0)
    state_pub.put(vec([0.0], Time(7, 0)))  # the initial state, late
    state_pub.put(vec([0.1], Time(7, 5)))  # the first state after the decision
    assert wait_until(lambda: len(inputs) == 2, timeout=10), inputs
    time.sleep(0.3)
    assert [m.header.stamp for m in inputs] == [Time(7, 0), Time(7, 5)]
    state_pub.put(vec([], Time(7, 6)))
    played.join(15)
    assert not played.is_alive() and client.trials_done == 1


def test_the_end_of_a_trial_declared_unrealizable_never_ends_the_next_one(bus_factory):
    """ChainsClient: after "unrealizable" the runner ends the trial at once; the client takes that end
    (an empty state) before its next START, so an end that is slow to arrive cannot end the next trial
    (a loaded fresh-clone CI run: the controller stopped answering its next trial, lost after 10 s)."""
    import threading

    import numpy as np

    from fmrc.domains.integrator_chains.client import ChainsClient
    from fmrc.domains.integrator_chains.generator import generate_instance, trial_rng
    from fmrc.domains.integrator_chains.instance import TrialsConfig

    conf = TrialsConfig(output_dim_bounds=(1, 1), number_integrators_bounds=(1, 1))
    runner, controller = bus_factory("fake_runner"), bus_factory("controller")
    instance_pub, state_pub = runner.publisher(INSTANCE), runner.publisher(STATE)
    inputs: list[VectorStamped] = []
    starts: list[float] = []
    running = [False]
    end_put = threading.Event()

    def on_input(m: VectorStamped) -> None:
        inputs.append(m)
        if len(inputs) == 1:  # "unrealizable": the trial ends (READY at once), its end message slow to come
            running[0] = False
            threading.Timer(0.5, lambda: (state_pub.put(vec([], Time(10, 1))), end_put.set())).start()

    runner.subscribe(INPUT, VectorStamped, on_input)

    def on_mode(req: ModeRequest) -> ModeReply:
        if req.mode == Mode.START and not running[0]:
            starts.append(time.monotonic())
            running[0] = True
            n = len(starts)
            inst = generate_instance(conf, trial_rng(5, n))
            threading.Timer(0.05, instance_pub.put, (ProblemInstanceJSON(Time(10 * n, 0), inst.dumps()),)).start()
            return ModeReply(True)
        return ModeReply(req.mode == Mode.READY and not running[0])

    runner.serve(MODE, ModeRequest, on_mode)

    class Policy:
        def __init__(self) -> None:
            self.decisions = 0

        def decide(self, instance):
            self.decisions += 1
            return self.decisions > 1  # the first trial: unrealizable

        def act(self, x):
            return np.zeros(1)

    client = ChainsClient(controller, Policy(), give_up_after=2.0)
    played = threading.Thread(target=client.run, args=(2,), daemon=True)
    played.start()
    assert wait_until(lambda: len(inputs) == 2, timeout=15), inputs  # the empty decision, then the second trial's
    assert inputs[0].v.point == [] and inputs[1].header.stamp == Time(20, 0)
    assert end_put.wait(5)
    time.sleep(0.3)  # the first trial's end has reached the client (the old client took it for the second's)
    state_pub.put(vec([0.1], Time(20, 5)))  # the second trial's first state after its decision: answered
    assert wait_until(lambda: len(inputs) == 3, timeout=10), inputs
    assert inputs[2].header.stamp == Time(20, 5)
    running[0] = False
    state_pub.put(vec([], Time(20, 6)))
    played.join(15)
    assert not played.is_alive() and client.trials_done == 2
