"""The cart-clearing runner core on the real pybullet world (no bus): the grasp guarantee, the bin
signal, the arrival variants, perception, the joint limits and every bad command."""

from __future__ import annotations

import json

import msgspec
import numpy as np
import pytest

from fmrc.domains.cart_clearing import protocol as P
from fmrc.domains.cart_clearing.geometry import footprint_polygon
from fmrc.domains.cart_clearing.instance import (
    Arrival,
    Bin,
    Cart,
    CartObject,
    Grasp,
    Partner,
    Perception,
    ProblemInstance,
    TrialsConfig,
)
from fmrc.domains.cart_clearing.messages import CellOccupancy, Float64MultiArray
from fmrc.domains.cart_clearing.runner import CartCore
from fmrc.domains.cart_clearing.world import World
from fmrc.events import Phase, Publish, TrialDone
from fmrc.msgs import Header, Mode, Time

T0 = 1_797_000_000 * 10**9
CTL = "ctl/1@host"
BINS = [Bin(id="b0", position=(0.25, 0.45), size=(0.18, 0.18), height=0.2),
        Bin(id="b1", position=(0.25, -0.45), size=(0.18, 0.18), height=0.2)]


def obj(oid: str, cells, priority: int = 0, bin_: str = "b0", height: float = 0.05) -> CartObject:
    return CartObject(id=oid, cells=cells, height=height, mass=0.3, priority=priority, bin=bin_)


def instance(carts=None, **over) -> ProblemInstance:
    carts = carts if carts is not None else [Cart(id="c0", objects=[obj("c0.a", [(1, 1), (2, 1)]),
                                                                   obj("c0.b", [(4, 3)], bin_="b1")])]
    base = dict(bins=BINS, carts=carts, time_limit=60.0, arrival=Arrival(variant="on_done", travel_time=0.1),
                perception=Perception(delay=0.2), bin_signal_delay=0.3, grasp=Grasp(failure_probability=0.0))
    base.update(over)
    return ProblemInstance(**base)


@pytest.fixture(scope="module")
def world():
    w = World()
    yield w
    w.close()


class Play:
    """A core playing one instance in lockstep, with the published messages kept by key."""

    def __init__(self, world: World, inst: ProblemInstance, seed: int = 1) -> None:
        self.core = CartCore(TrialsConfig(number_trials=1), seed, clock="lockstep", instances=[inst], world=world,
                             partner_prefix="partner/")
        self.inst = inst
        self.published: dict[str, list] = {}
        self.record: dict | None = None
        self.take(self.core.begin(T0))
        ok, events = self.core.handle_mode(Mode.START, T0, CTL)
        assert ok
        self.take(events)

    def take(self, events) -> None:
        for e in events:
            if isinstance(e, Publish):
                self.published.setdefault(e.name, []).append(e.msg)
            elif isinstance(e, TrialDone):
                self.record = e.record

    @property
    def q(self) -> np.ndarray:
        return np.array(self.published[P.JOINT_STATES][-1].position)

    def step(self, target=None, n: int = 1) -> None:
        for _ in range(n):
            if self.record is not None:
                return
            self.take(self.core.handle_command(Float64MultiArray(list(self.q if target is None else target)), T0, CTL))
            self.take(self.core.step(wall_ns=T0))

    def move_to(self, q, limit: int = 400) -> None:
        for _ in range(limit):
            if np.allclose(self.q, q, atol=1e-9) or self.record is not None:
                return
            step = 0.9 * self.core.vmax * self.inst.period
            self.step(self.q + np.clip(np.asarray(q) - self.q, -step, step))
        raise AssertionError("the arm did not get there")

    def tip_to(self, point) -> None:
        q = self.core.world.ik(np.asarray(point, dtype=float), rest=self.q)
        self.move_to(q)
        assert np.linalg.norm(self.core.world.end_effector()[1] - point) < 2e-3

    def above(self, cell, height: float, gap: float = 0.012) -> np.ndarray:
        s = self.inst.cart.cell_size
        return self.core.world.cart_to_world(np.array([(cell[0] + 0.5) * s, (cell[1] + 0.5) * s, height + gap]))

    def call(self, service: str):
        reply, events = self.core.handle_trigger(service, T0, CTL)
        self.take(events)
        return reply

    def wait_until(self, predicate, limit: int = 200) -> int:
        for k in range(limit):
            if predicate():
                return k
            self.step()
        raise AssertionError("never happened")

    def station(self) -> str:
        return self.published[P.STATUS][-1].at_station if P.STATUS in self.published else ""

    def events(self, kind: str) -> list[dict]:
        return [e for e in self.core.trial.events if e["kind"] == kind] if self.record is None else \
            [e for e in self.record["events"] if e["kind"] == kind]


def test_a_grasp_may_fail_but_the_kth_consecutive_attempt_surely_succeeds(world):
    k = 4
    inst = instance(grasp=Grasp(failure_probability=0.95, max_attempts=k))
    attempts = []
    for seed in range(6):
        p = Play(world, inst, seed)
        p.wait_until(lambda p=p: p.published.get(P.OBJECTS))
        p.tip_to(p.above((1, 1), 0.05))
        n = 1
        while not p.call("grasp").success:
            n += 1
            assert n <= k, "more than K consecutive requests failed"
        attempts.append(n)
        assert p.core.trial.held.id == "c0.a"
    assert max(attempts) == k  # with p = 0.95 the guarantee is what ends almost every run
    assert all(e["attempt"] == i + 1 for i, e in enumerate(p.events("grasp")))


def test_grasps_outside_the_region_are_refused_and_do_not_count(world):
    p = Play(world, instance())
    p.wait_until(lambda: p.published.get(P.OBJECTS))
    p.tip_to(p.above((1, 1), 0.05, gap=0.06))  # above max_gap
    reply = p.call("grasp")
    assert not reply.success and "grasp region" in reply.message
    p.tip_to(p.above((0, 0), 0.0))  # an empty cell
    assert not p.call("grasp").success
    assert [e["reason"] for e in p.events("grasp")] == ["outside_region", "outside_region"]
    assert p.core.trial.held is None and p.core.trial.attempts == ("", 0)


def test_the_bin_signal_comes_after_its_delay_and_bins_are_judged(world):
    p = Play(world, instance(bin_signal_delay=2.0))
    p.wait_until(lambda: p.published.get(P.OBJECTS))
    p.tip_to(p.above((1, 1), 0.05))
    assert p.call("grasp").success
    grasped = p.core.trial.tau()
    p.wait_until(lambda: p.published.get(P.BIN_SIGNAL))
    signal = p.published[P.BIN_SIGNAL][-1]
    assert (signal.object, signal.bin) == ("c0.a", "b0")
    assert p.events("bin_signal")[0]["t"] == pytest.approx(grasped + 2.0)
    # the held object moved with the tool
    scene = p.published[P.SCENE][-1]
    assert scene.held == "c0.a" and [o.state for o in scene.objects if o.id == "c0.a"] == ["held"]
    p.tip_to(np.array([0.25, -0.45, 0.35]))  # over b1: the wrong bin
    assert p.call("release").success
    # the second object: released before its signal, in its right bin
    p.tip_to(p.above((4, 3), 0.05))
    assert p.call("grasp").success
    p.tip_to(np.array([0.25, -0.45, 0.35]))
    p.call("release")
    outcomes = p.core.trial.carts[0]["objects"]
    assert outcomes == {"c0.a": "wrong_bin", "c0.b": "before_signal"}
    release = p.events("release")
    assert [(e["bin"], e["signalled"], e["correct"]) for e in release] == [("b1", "b0", False), ("b1", None, False)]


def test_a_release_away_from_a_bin_drops_the_object(world):
    p = Play(world, instance())
    p.wait_until(lambda: p.published.get(P.OBJECTS))
    p.tip_to(p.above((4, 3), 0.05))
    assert p.call("grasp").success
    p.step(n=20)
    p.tip_to(np.array([0.45, 0.3, 0.45]))
    reply = p.call("release")
    assert reply.success and "dropped" in reply.message
    assert p.core.trial.carts[0]["objects"]["c0.b"] == "dropped"
    assert not p.call("release").success  # nothing held


def test_perception_comes_after_its_delay_with_the_true_outlines(world):
    p = Play(world, instance(perception=Perception(delay=0.4)))
    p.wait_until(lambda: p.published.get(P.STATUS) and p.published[P.STATUS][-1].at_station)
    arrived = p.core.trial.tau()
    assert not p.published.get(P.OBJECTS)
    p.wait_until(lambda: p.published.get(P.OBJECTS))
    assert p.core.trial.tau() == pytest.approx(arrived + 0.4)
    seen = {b.id: b for b in p.published[P.OBJECTS][-1].objects}
    assert [tuple(v) for v in seen["c0.a"].polygon] == footprint_polygon([(1, 1), (2, 1)], p.inst.cart.cell_size)
    assert seen["c0.a"].height == 0.05


def test_perception_noise_moves_the_vertices_but_not_the_truth(world):
    p = Play(world, instance(perception=Perception(delay=0.0, noise=0.005)))
    p.wait_until(lambda: p.published.get(P.OBJECTS))
    box = next(b for b in p.published[P.OBJECTS][-1].objects if b.id == "c0.a")
    true = np.array(footprint_polygon([(1, 1), (2, 1)], p.inst.cart.cell_size))
    err = np.abs(np.array(box.polygon) - true)
    assert 0 < err.max() < 0.03
    scene = p.published[P.SCENE][-1]
    assert [list(c) for c in next(o for o in scene.objects if o.id == "c0.a").cells] == [[1, 1], [2, 1]]


def two_carts():
    return [Cart(id=f"c{k}", objects=[obj(f"c{k}.a", [(0, 0)])]) for k in range(2)]


def test_on_ready_carts_come_after_ready_and_leave_on_done(world):
    p = Play(world, instance(carts=two_carts(), arrival=Arrival(variant="on_ready", travel_time=0.5)))
    p.step(n=10)
    assert p.station() == "" and not p.core.trial.events  # nothing comes by itself
    assert p.call("ready").success
    assert not p.call("ready").success  # one on its way already
    asked = p.core.trial.tau()
    p.wait_until(lambda: p.station() == "c0")
    assert p.core.trial.tau() == pytest.approx(asked + 0.5)
    assert not p.call("ready").success  # a cart is there
    assert p.call("done").success  # with its object still on it
    assert p.events("cart_left")[0]["remaining"] == ["c0.a"]
    p.step()
    assert p.station() == ""
    assert p.call("ready").success
    p.wait_until(lambda: p.station() == "c1")
    p.call("done")
    p.step(n=2)
    assert p.record["end_reason"] == "all_carts"
    assert [c["objects"] for c in p.record["carts"]] == [{"c0.a": "left_on_cart"}, {"c1.a": "left_on_cart"}]


def test_on_done_carts_follow_each_done_and_never_need_ready(world):
    p = Play(world, instance(carts=two_carts(), arrival=Arrival(variant="on_done", travel_time=0.3)))
    assert not p.call("ready").success
    p.wait_until(lambda: p.station() == "c0")
    assert p.core.trial.tau() == pytest.approx(0.3)
    p.step(n=40)
    assert p.station() == "c0"  # no dwell limit
    p.call("done")
    done = p.core.trial.tau()
    p.wait_until(lambda: p.station() == "c1")
    assert p.core.trial.tau() == pytest.approx(done + 0.3)


def test_rate_carts_queue_up_to_the_capacity_and_the_rest_are_turned_away(world):
    carts = [Cart(id=f"c{k}", objects=[obj(f"c{k}.a", [(0, 0)])]) for k in range(4)]
    arrival = Arrival(variant="rate", travel_time=0.2, dwell_time=1.0, queue_capacity=1, times=[0.5, 0.6, 0.7, 3.0])
    p = Play(world, instance(carts=carts, arrival=arrival))
    p.wait_until(lambda: p.core.trial.tau() >= 0.75)
    kinds = [(e["kind"], e.get("cart")) for e in p.core.trial.events if e["kind"].startswith("cart_")]
    # c2 appears at 0.7 while c0 is still on its way (it arrives in that same step) and c1 waits
    assert kinds == [("cart_incoming", "c0"), ("cart_queued", "c1"), ("cart_turned_away", "c2"),
                     ("cart_arrived", "c0")]
    assert p.published[P.STATUS][-1].queue == ["c1"]
    p.wait_until(lambda: p.station() == "c1")
    left = p.events("cart_left")[0]
    assert left["cart"] == "c0" and left["why"] == "dwell" and left["t"] == pytest.approx(0.7 + 1.0)
    p.wait_until(lambda: p.record is not None, limit=400)
    assert p.record["end_reason"] == "all_carts"
    assert [c.get("why") for c in p.record["carts"]] == ["dwell", "dwell", "turned_away", "dwell"]
    assert p.record["carts"][2]["objects"] == {"c2.a": "turned_away"}


def test_the_trial_ends_at_its_time_limit(world):
    p = Play(world, instance(time_limit=1.0))
    p.step(n=30)
    assert p.record["end_reason"] == "time_limit" and p.record["steps"] == 20
    assert p.record["carts"][0]["why"] == "trial_end"
    assert len(p.record["trajectory"]) == 21 and p.core.phase is Phase.FINISHED


def test_joint_limits_clip_and_record_every_command_outside_them(world):
    p = Play(world, instance())
    q0 = p.q
    far = q0.copy()
    far[0] += 1.0  # farther than one period at the velocity limit
    far[1] = 5.0  # beyond the position limit
    p.step(far)
    dq = p.q - q0
    assert dq[0] == pytest.approx(p.core.vmax[0] * p.inst.period)
    assert dq[1] == pytest.approx(p.core.vmax[1] * p.inst.period)
    assert p.q[1] <= p.core.upper[1]
    kinds = [v["kind"] for v in p.core.trial.violations]
    assert kinds == ["joint_position_limit", "joint_velocity_limit"]
    assert p.core.trial.violations[0]["applied"][1] == pytest.approx(p.core.upper[1])


def test_an_acceleration_limit_is_enforced_when_the_instance_sets_one(world):
    from fmrc.domains.cart_clearing.instance import Arm

    p = Play(world, instance(arm=Arm(max_acceleration=2.0)))
    q0 = p.q
    far = q0 + 1.0
    p.step(far)
    assert np.allclose(p.q - q0, 2.0 * p.inst.period ** 2)  # v0 = 0: at most a * dt after one step
    assert "joint_acceleration_limit" in p.core.trial.violation_counts


def test_bad_commands_are_rejected_recorded_and_never_applied(world):
    p = Play(world, instance())
    q0 = p.q
    core = p.core
    p.take(core.handle_command(Float64MultiArray([0.1] * 6), T0, CTL))
    p.take(core.handle_command(Float64MultiArray([float("nan")] * 7), T0, CTL))
    p.take(core.handle_command(Float64MultiArray([0.3] * 7), T0, "intruder/2@host"))
    p.take(core.reject("command", T0, "malformed", "not JSON", b"{oops", sender=CTL))
    assert not core.ready_to_step
    reply = core.handle_trigger("grasp", T0, "intruder/2@host")[0]
    assert not reply.success
    p.step()
    assert np.allclose(p.q, q0)
    counts = core.trial.rejected_counts
    assert counts == {"wrong_length": 1, "not_finite": 1, "foreign": 2, "malformed": 1}
    assert core.trial.rejected[3]["payload"] == "{oops"
    assert not core.trial.violations


def test_commands_before_start_and_after_the_trial_are_rejected(world):
    core = CartCore(TrialsConfig(number_trials=2), 3, clock="lockstep", instances=[instance(time_limit=0.1)],
                    world=world)
    core.begin(T0)
    core.handle_command(Float64MultiArray([0.0] * 7), T0 + 10**9, CTL)  # long after nothing: before_start
    core.handle_mode(Mode.START, T0 + 2 * 10**9, CTL)
    for _ in range(2):
        core.handle_command(Float64MultiArray(list(core.trial.q)), T0 + 3 * 10**9, CTL)
        events = core.step(wall_ns=T0 + 3 * 10**9)
    first = next(e.record for e in events if isinstance(e, TrialDone))
    assert first["rejected_input_counts"] == {"before_start": 1}
    core.handle_command(Float64MultiArray([0.0] * 7), T0 + 3 * 10**9 + 1000, CTL)  # an answer to the last state
    assert not core.trial.rejected_counts and core.trial.late_answers == 1  # not applied, nor stale nor early
    # within the window too, but from a sender that drove nothing in the ended trial: early for this one
    core.handle_command(Float64MultiArray([0.0] * 7), T0 + 3 * 10**9 + 2000, "other/2@h")
    assert core.trial.rejected_counts == {"before_start": 1} and core.trial.late_answers == 1
    core.handle_command(Float64MultiArray([0.0] * 7), T0 + 4 * 10**9, CTL)  # 1 s after: early
    assert core.trial.rejected_counts == {"before_start": 2}


def test_in_lockstep_the_controllers_late_answer_to_the_last_state_is_late_however_late(world):
    core = CartCore(TrialsConfig(number_trials=2), 3, clock="lockstep", instances=[instance(time_limit=0.1)],
                    world=world)
    core.begin(T0)
    core.handle_mode(Mode.START, T0 + 10**9, CTL)
    for _ in range(2):
        core.handle_command(Float64MultiArray(list(core.trial.q)), T0 + 2 * 10**9, CTL)
        core.step(wall_ns=T0 + 2 * 10**9)
    late = T0 + 5 * 10**9  # 3 s after the end (a loaded machine)
    core.handle_command(Float64MultiArray([0.0] * 7), late, "other/2@h")  # not the trial's controller
    core.handle_command(Float64MultiArray([0.0] * 7), late, CTL)  # its answer to the last state
    core.handle_command(Float64MultiArray([0.0] * 7), late, CTL)  # one more: early for the next trial
    assert [r["reason"] for r in core.trial.rejected] == ["before_start", "before_start"]
    assert core.trial.late_answers == 1


def test_the_partner_occupancy_blocks_grasps_and_lets_the_helpful_partner_take(world):
    inst = instance(partner=Partner(strategy="helpful"))
    p = Play(world, inst)
    core = p.core

    def occupy(cells, stamp=None):
        stamp = core.trial.last_stamp_ns if stamp is None else stamp
        p.take(core.handle_occupancy(CellOccupancy(Header(Time.from_ns(stamp)), "c0", cells, []), T0, "partner/3@h"))

    # lockstep: the step waits for the partner's answer too
    p.take(core.handle_command(Float64MultiArray(list(p.q)), T0, CTL))
    assert not core.ready_to_step
    occupy([])
    assert core.ready_to_step
    p.take(core.step(wall_ns=T0))
    for _ in range(12):
        occupy([(1, 1)])
        p.step()
    q = core.world.ik(p.above((1, 1), 0.05), rest=p.q)
    for _ in range(300):
        if np.allclose(p.q, q, atol=1e-9):
            break
        occupy([(1, 1)])
        step = 0.9 * core.vmax * inst.period
        p.step(p.q + np.clip(q - p.q, -step, step))
    reply = p.call("grasp")
    assert not reply.success and "partner" in reply.message
    occupy([(9, 9)])  # outside the grid
    occupy([(1, 1)], stamp=core.trial.last_stamp_ns - 1)  # not the latest state
    assert core.trial.rejected_counts == {"out_of_grid": 1, "stale": 1}
    assert not core.handle_take("c0.a", T0, "partner/3@h")[0].success  # only one of its two cells
    occupy([(1, 1), (2, 1)])
    p.take(core.handle_occupancy(CellOccupancy(Header(Time.from_ns(core.trial.last_stamp_ns)), "c0", [], []), T0, CTL))
    assert not core.handle_take("c0.a", T0, CTL)[0].success  # the controller is not the partner
    assert core.trial.rejected_counts["foreign"] == 2 and core.trial.occupied == {(1, 1), (2, 1)}
    assert core.handle_take("c0.a", T0, "partner/3@h")[0].success
    assert core.trial.carts[0]["objects"]["c0.a"] == "taken_by_partner"
    p.step()
    assert "c0.a" not in {b.id for b in p.published[P.OBJECTS][-1].objects}
    record_rows = core.trial.occupied_rows
    assert record_rows[-1][2] == [[1, 1], [2, 1]]


def test_a_whole_trial_records_a_replayable_trajectory_and_a_json_record(world):
    p = Play(world, instance(time_limit=0.5))
    p.step(n=20)
    rec = json.loads(msgspec.json.encode({k: (list(v) if k == "trajectory" else v) for k, v in p.record.items()}))
    assert rec["trajectory_columns"][2:] == [f"q.{n}" for n in rec["joint_names"]]
    assert len(rec["trajectory"][0]) == 9 and rec["problem_instance"]["carts"][0]["id"] == "c0"
    assert rec["time_base"] == "simulated" and rec["clock"] == "lockstep"


def _scripted_record(world: World, inst: ProblemInstance, steps: int) -> dict:
    from .scripted import Picker

    p = Play(world, inst, seed=5)
    picker = Picker(inst.public())
    try:
        for _ in range(steps):
            if p.record is not None:
                break
            picker.objects = (p.published.get(P.OBJECTS) or [None])[-1]
            picker.status = (p.published.get(P.STATUS) or [None])[-1]
            for s in p.published.get(P.BIN_SIGNAL, []):
                picker.signals[s.object] = s.bin
            target, service = picker.act(p.q)
            if service is not None:
                picker.replied(service, p.call(service), p.q)
            p.step(target)
    finally:
        picker.close()
    return p.record or p.core._record(p.core.trial, "unfinished")


def test_a_trial_is_reproducible_from_its_seed(world):
    inst = instance(grasp=Grasp(failure_probability=0.5, max_attempts=3), perception=Perception(delay=0.1, noise=0.003))
    a, b = (_scripted_record(world, inst, 260) for _ in range(2))
    assert a["events"] == b["events"] and list(a["trajectory"]) == list(b["trajectory"])
    assert any(e["kind"] == "release" for e in a["events"])


def test_the_panda_arm_picks_and_places_too():
    from fmrc.domains.cart_clearing.instance import Arm

    w = World()
    try:
        rec = _scripted_record(w, instance(arm=Arm(model="panda")), 600)
    finally:
        w.close()
    assert rec["joint_names"][0] == "panda_joint1"
    assert rec["carts"][0]["objects"] == {"c0.a": "right_bin", "c0.b": "right_bin"}


def test_the_organiser_restarts_and_resets_trials_and_the_controller_cannot(world):
    core = CartCore(TrialsConfig(number_trials=2), 4, clock="lockstep", instances=[instance(), instance(time_limit=5)],
                    world=world)
    core.begin(T0)
    assert core.handle_mode(Mode.START, T0, CTL)[0]
    first = core.trial
    ok, events = core.handle_mode(Mode.RESTART, T0, CTL, offered=frozenset({Mode.READY, Mode.START}))
    assert not ok and core.trial is first  # the controller's key offers READY and START only
    ok, events = core.handle_mode(Mode.RESTART, T0, None)
    records = [e.record for e in events if isinstance(e, TrialDone)]
    assert ok and records[0]["end_reason"] == "restart" and core.completed == 0
    assert core.trial.instance == first.instance and core.trial.restarts == 1 and core.phase is Phase.READY
    core.handle_mode(Mode.START, T0, CTL)
    ok, events = core.handle_mode(Mode.RESET, T0, None)
    assert ok and core.completed == 1 and core.trial.instance.time_limit == 5
