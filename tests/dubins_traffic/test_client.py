"""The controller SDK (DubinsClient) against a real maestro process: the bundled reference on it plays
lockstep trials to their end answering every state; a slow driver acts on the newest pose only; when
the maestro dies mid-trial the client returns within a bound."""

from __future__ import annotations

import json
import sys
import threading
import time
from pathlib import Path

from fmrc.domains.dubins_traffic.client import DubinsClient
from fmrc.domains.dubins_traffic.generator import draw_trial
from fmrc.domains.dubins_traffic.instance import TrialsConfig
from fmrc.domains.dubins_traffic.messages import Odometry
from fmrc.domains.dubins_traffic.protocol import EGO_ODOM
from fmrc.launch import stop_process
from fmrc.results import load

from ..conftest import start
from ..test_bus import wait_until


def _conf(tmp_path, duration: int, trials: int | None) -> str:
    conf = tmp_path / "conf.json"
    conf.write_text(json.dumps({
        "version": 0, "problem_domain": "dubins_traffic",
        "rnd": {"version": 0, "length": 3, "transform": [0, 0, 0], "shape": [2, 3]},
        "e-agents": [{"type": "fmrc/wander", "name": "a0"}], "number_e_agents_bounds": [0, 0],
        "duration_bounds": [duration, duration], "number_goals_bounds": [2, 2],
        **({"number_trials": trials} if trials is not None else {})}))
    return str(conf)


def test_the_reference_controller_on_the_sdk_answers_every_lockstep_state_of_listed_instances(router, tmp_path):
    """Also `--instances` over the bus: the maestro plays the listed instances, in order."""
    conf = TrialsConfig.from_dict(json.loads(Path(_conf(tmp_path, 3, 2)).read_text()))
    listed = [draw_trial(conf, s).instance.to_dict() for s in (11, 12)]
    instances = tmp_path / "instances.json"
    instances.write_text(json.dumps(listed))
    results = tmp_path / "results.json"
    maestro = start([sys.executable, "-m", "fmrc", "node", "dubins-maestro", "--connect", router, "--seed", "5",
                     "--clock", "lockstep", "--period", "0.1", "--step-budget", "5", "--trialconf",
                     _conf(tmp_path, 3, None), "--instances", str(instances), "--results", str(results)],
                    tmp_path / "maestro.log")
    controller = start([sys.executable, "-m", "fmrc", "node", "dubins-controller", "reference", "--connect", router],
                       tmp_path / "controller.log")
    try:
        assert maestro.wait(60) == 0, (tmp_path / "maestro.log").read_text()
        controller.wait(30)  # the maestro is gone: the client gives up within its bound
        data = load(results)
        trials = data["trials"]
        assert len(trials) == 2 and data["instances"] == str(instances)  # one trial per listed instance
        for t, inst in zip(trials, listed, strict=True):
            assert {k: v for k, v in t["problem_instance"].items() if k != "spawn"} == inst
            assert t["end_reason"] == "duration" and t["steps"] == 30
            assert t["step_budget_expired"] == 0, "a state the reference did not answer"
            assert set(t["rejected_input_counts"]) <= {"stale"}
            assert t["controller"].startswith("dubins_reference_controller/")
            xy = [(r[4], r[5]) for r in t["trajectory"]]  # ego.x, ego.y
            assert xy[0] != xy[-1], "the reference did not drive"
    finally:
        stop_process(maestro, grace=2)
        stop_process(controller, grace=2)


class SlowDriver:
    def __init__(self) -> None:
        self.calls = 0

    def act(self, t, pose, others):
        self.calls += 1
        time.sleep(0.25)  # five periods of 0.05 s
        return 0.1, 0.0


def test_a_slow_driver_acts_on_the_newest_pose_and_the_client_returns_when_the_maestro_dies(
        router, bus_factory, tmp_path):
    maestro = start([sys.executable, "-m", "fmrc", "node", "dubins-maestro", "--connect", router, "--seed", "5",
                     "--period", "0.05", "--trialconf", _conf(tmp_path, 120, 1), "--results",
                     str(tmp_path / "r.json")], tmp_path / "maestro.log")
    try:
        assert wait_until(lambda: "maestro ready" in (tmp_path / "maestro.log").read_text(), timeout=30)
        drivers: list[SlowDriver] = []
        client = DubinsClient(bus_factory("sdk_controller"), lambda inst: drivers.append(SlowDriver()) or drivers[-1],
                              give_up_after=2.0)
        states: list[Odometry] = []
        bus_factory("watcher").subscribe(EGO_ODOM, Odometry, states.append)
        played: list[int] = []
        runner = threading.Thread(target=lambda: played.append(client.run()), daemon=True)
        runner.start()
        assert wait_until(lambda: len(states) > 40, timeout=30), (tmp_path / "maestro.log").read_text()
        maestro.kill()
        maestro.wait(5)
        killed = time.monotonic()
        runner.join(20)
        assert played == [0], "run() did not return after the maestro died"
        assert time.monotonic() - killed < 15
        (driver,) = drivers
        # about one call per 0.25 s, not one per state: the backlog of stale poses was skipped
        assert 0 < driver.calls <= len(states) / 3, (driver.calls, len(states))
        assert client.commands_sent == driver.calls
    finally:
        stop_process(maestro, grace=1)



class StillDriver:
    def act(self, t, pose, others):
        return 0.0, 0.0


def test_a_start_whose_reply_comes_too_late_is_played_all_the_same(bus_factory, tmp_path):
    """START's reply after the client's 2 s timeout (a loaded bus): the trial began all the same, so
    the driver already in place answers its states and the trial is played to its end (once, the
    client took the lost reply for a refused START and let the trial run without it)."""
    from fmrc.domains.dubins_traffic.messages import Pose, PoseWithCovariance, Twist, TwistWithCovariance, Vector3
    from fmrc.domains.dubins_traffic.protocol import INSTANCE, MODE, velocity_key
    from fmrc.domains.dubins_traffic.runner import Mode
    from fmrc.msgs import Header, ModeReply, ModeRequest, ProblemInstanceJSON, Time

    maestro = bus_factory("fake_maestro")
    instance_pub, odom_pub = maestro.publisher(INSTANCE, latched=True), maestro.publisher(EGO_ODOM)
    commands: list[Twist] = []
    maestro.subscribe(velocity_key("ego"), Twist, commands.append)
    running = [False]

    def odom(stamp: Time) -> Odometry:
        return Odometry(Header(stamp, "odom"), "ego/base_footprint", PoseWithCovariance(Pose.planar(0, 0, 0)),
                        TwistWithCovariance(Twist(Vector3(), Vector3())))

    def on_mode(req: ModeRequest) -> ModeReply:
        if req.mode != Mode.START:
            return ModeReply(req.mode == Mode.READY and not running[0])
        running[0] = True
        threading.Timer(0.1, odom_pub.put, (odom(Time(10, 0)),)).start()  # the trial's first state
        time.sleep(2.5)  # the reply comes after the client's 2 s timeout
        return ModeReply(True)

    maestro.serve(MODE, ModeRequest, on_mode)
    drawn = draw_trial(TrialsConfig.from_dict(json.loads(Path(_conf(tmp_path, 5, 1)).read_text())), 1)
    instance_pub.put(ProblemInstanceJSON(Time(9, 0), json.dumps(drawn.instance.to_dict())))
    client = DubinsClient(bus_factory("sdk_controller"), lambda inst: StillDriver(), give_up_after=2.0)
    played: list[int] = []
    runner = threading.Thread(target=lambda: played.append(client.run(1)), daemon=True)
    runner.start()
    assert wait_until(lambda: len(commands) >= 1, timeout=20), "the driver never answered the trial's first state"
    odom_pub.put(odom(Time(10, 50_000_000)))
    assert wait_until(lambda: len(commands) >= 2, timeout=10)
    running[0] = False
    instance_pub.put(ProblemInstanceJSON(Time(10, 100_000_000), ""))  # the trial's end
    runner.join(15)
    assert played == [1]


class RecordingDriver:
    def __init__(self) -> None:
        self.seen: list[tuple[float, float | None]] = []  # (state time, the x the tracker gave car a0)

    def act(self, t, pose, others):
        self.seen.append((t, float(others["a0"][0]) if "a0" in others else None))
        return 0.0, 0.0


def test_every_state_is_answered_with_the_tracker_measurement_published_just_before_it(bus_factory, tmp_path):
    """The maestro puts a state's measurements (the tracker's key) before the ego's odometry, on one
    link: the driver acting on that odometry sees them, not the previous state's (the client takes the
    tracker's newest message when it acts on a pose, instead of waiting for a subscription thread of
    its own to run), at every one of 80 lockstep states."""
    from fmrc.domains.dubins_traffic.messages import Pose, PoseWithCovariance, TrackedPoses, Twist, TwistWithCovariance, Vector3
    from fmrc.domains.dubins_traffic.protocol import INSTANCE, MODE, TRACKED, velocity_key
    from fmrc.domains.dubins_traffic.runner import Mode
    from fmrc.msgs import Header, ModeReply, ModeRequest, ProblemInstanceJSON, Time

    maestro = bus_factory("fake_maestro")
    instance_pub, odom_pub = maestro.publisher(INSTANCE, latched=True), maestro.publisher(EGO_ODOM)
    tracked_pub = maestro.publisher(TRACKED)
    commands: list[Twist] = []
    maestro.subscribe(velocity_key("ego"), Twist, commands.append)
    started = threading.Event()

    def on_mode(req: ModeRequest) -> ModeReply:
        if req.mode == Mode.START:
            started.set()
            return ModeReply(True)
        return ModeReply(req.mode == Mode.READY and not started.is_set())

    maestro.serve(MODE, ModeRequest, on_mode)
    drawn = draw_trial(TrialsConfig.from_dict(json.loads(Path(_conf(tmp_path, 5, 1)).read_text())), 1)
    instance_pub.put(ProblemInstanceJSON(Time(9, 0), json.dumps(drawn.instance.to_dict())))
    drivers: list[RecordingDriver] = []
    client = DubinsClient(bus_factory("sdk_controller"), lambda inst: drivers.append(RecordingDriver()) or drivers[-1],
                          give_up_after=2.0)
    runner = threading.Thread(target=lambda: client.run(1), daemon=True)
    runner.start()
    assert started.wait(20)
    states = 80
    for k in range(1, states + 1):
        stamp = Time(10 + k, 0)
        tracked_pub.put(TrackedPoses(Header(stamp), ["ego", "a0"], [Pose.planar(0.0, 0.0, 0.0),
                                                                   Pose.planar(float(k), 1.0, 0.0)]))
        odom_pub.put(Odometry(Header(stamp, "odom"), "ego/base_footprint", PoseWithCovariance(Pose.planar(0, 0, 0)),
                              TwistWithCovariance(Twist(Vector3(), Vector3()))))
        assert wait_until(lambda k=k: len(commands) >= k, timeout=10), f"state {k} was not answered"
    instance_pub.put(ProblemInstanceJSON(Time(10 + states + 1, 0), ""))  # the trial's end
    runner.join(15)
    (driver,) = drivers
    assert driver.seen == [(10.0 + k, float(k)) for k in range(1, states + 1)]
