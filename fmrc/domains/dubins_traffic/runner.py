"""The simulator and trial runner ("maestro") as a pure state machine: no I/O, no clock.

Times are epoch nanoseconds handed in by the shell (``node.py`` on ``fmrc.runner_shell``); what the core
wants published comes back as ``Publish`` events, finished trials as
``TrialDone`` events, so the same core runs in a test, a benchmark, or a node.

A trial: the core draws (instance, hidden duration, spawn poses) from the
trials configuration and the seed, and publishes the instance at once (phase
``ready``), so the controller's time to begin (instance stamp -> START) is
measurable.  START publishes the initial state (``gazebo/model_states`` and
every ``<car>/odom``) and play begins (``running``): every ``period`` every
car's held command is applied for exactly one period with the closed-form
unicycle solution, and the new state is published.  A command older than
``command_timeout`` (simulated seconds) decays to zero, like a Kobuki's.  When
the hidden duration has elapsed, an EMPTY problemjson on the instance key ends
the trial, the record is handed out, and the next instance is published.

RESET ends a trial in progress (it counts) and draws a new one; in ``ready`` it
redraws the unseen one.  RESTART ends the trial in progress without counting
it and offers the same instance and spawn poses again (its time to begin still
runs from the first moment the instance was available).  Both are the
organiser's: the controller's mode service offers READY and START only.

Who drives which car: the ego car's controller is the sender of the START that
began the trial (None: an anonymous controller, whose commands carry no
sender); an e-agent car belongs to the first sender that commands it in the
trial whose node is that e-agent's (``owners``).  Any other sender's command
is rejected as ``foreign`` and never applied.

Every bad command is rejected with a reason (malformed, not_finite, stale,
before_start, not_in_trial, foreign; an answer to the ended trial is no fault and
only counted, ``record_late_answer``) or, when it is a command but breaks a
rule, applied clipped and recorded as a violation (input_bounds: |u| > umax or
|omega| > omega_max; ignored_components: non-zero linear.y/z or angular.x/y).
Every ``time`` in a record's rejected commands and violations is simulated time
(``time_base``; in real time simulated time is wall time), every ``wall_time``
wall time.
"""

from __future__ import annotations

import math
from collections import Counter
from collections.abc import Sequence
from dataclasses import dataclass, field, replace
from typing import Any

import numpy as np

from ...events import (
    Event,
    Log,
    OwedAnswers,
    Phase,
    Publish,
    SimulatedTrials,
    record_late_answer,
    record_rejection,
    restart_or_reset,
    tally,
    timing_stats,
)
from ...msgs import ORGANISER_MODES, Header, Mode, ProblemInstanceJSON, Time
from ...results import Trajectory
from .dynamics import step
from .generator import draw_trial
from .instance import EGO, ListedTrial, ProblemInstance, TrialsConfig
from .lanes import LaneGeometry, spawn_poses
from .messages import (
    ModelStates,
    Odometry,
    PoseWithCovariance,
    Twist,
    TwistWithCovariance,
    Vector3,
    pose_msgs,
)
from .protocol import INSTANCE, MODEL_STATES, ORGANISER_MODE, odom_key
from .record import trajectory_columns

# the reference's MMode: no PAUSE/UNPAUSE in this domain
OFFERED_MODES = frozenset({Mode.RESET, Mode.RESTART, Mode.READY, Mode.START})
# commands arriving within max(4 periods, this) after a trial ended answer its last state: late answers
LATE_ANSWER_WINDOW_NS = 500_000_000
# the owner of an e-agent car the runner's own process plays (``owners``); set by the runner's
# configuration, never taken from a message
IN_PROCESS = "<played in the maestro's process>"
TIME_BASE = "simulated"  # of every `time` in rejected_inputs and violations (wall time in real time)


def trial_seed(seed: int, number: int) -> int:
    """The integer seed of trial `number` of a run seeded with `seed` (recorded per trial)."""
    return int(np.random.SeedSequence([seed, number]).generate_state(1)[0])


@dataclass
class _Trial:
    number: int
    seed: int
    instance: ProblemInstance
    duration: int
    cars: list[str]
    poses: np.ndarray
    instance_ns: int
    available_ns: int  # first publication of this instance (a restarted trial keeps it)
    restarts: int = 0
    controller: str | None = None  # the START sender (None: anonymous)
    owners: dict[str, str | None] = field(default_factory=dict)  # e-agent car -> the sender driving it
    start_ns: int | None = None  # simulated time of the initial state
    start_wall_ns: int | None = None  # when START was asked
    last_stamp_ns: int | None = None
    steps: int = 0
    u: np.ndarray = field(default_factory=lambda: np.zeros(0))
    omega: np.ndarray = field(default_factory=lambda: np.zeros(0))
    last_cmd_ns: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype=np.int64))
    answered: set[str] = field(default_factory=set)
    ego_commands: int = 0  # the controller's commands in play (lockstep: against the states published)
    rows: Trajectory = field(default_factory=Trajectory)
    rejected: list[dict] = field(default_factory=list)
    rejected_counts: Counter = field(default_factory=Counter)
    late_answers: int = 0  # answers to the trial before this one, come after its end (record_late_answer)
    violations: list[dict] = field(default_factory=list)
    violation_counts: Counter = field(default_factory=Counter)
    lateness_ns: list[int] = field(default_factory=list)
    budget_expired: int = 0
    first_wall_ns: int | None = None
    last_wall_ns: int | None = None

    def __post_init__(self) -> None:
        # car -> its first index in `cars` (list.index's answer): every command looks its car up
        self._indices: dict[str, int] = {}
        for k, car in enumerate(self.cars):
            self._indices.setdefault(car, k)
        # every car's odometry key and child frame, for every state's messages
        self.odometry_names = [(odom_key(car), f"{car}/base_footprint") for car in self.cars]

    def index(self, car: str) -> int | None:
        return self._indices.get(car)

    def started_ns(self) -> int:
        """The simulated time of the initial state (of a trial in play)."""
        if self.start_ns is None:
            raise RuntimeError(f"trial {self.number} has not started")
        return self.start_ns


class MaestroCore(SimulatedTrials):
    INSTANCE_KEY = INSTANCE

    def __init__(
        self,
        conf: TrialsConfig,
        seed: int,
        number_trials: int | None = None,
        clock: str = "realtime",
        period: float = 0.05,
        command_timeout: float = 0.5,
        owners: dict[str, str] | None = None,
        instances: Sequence[ListedTrial] | None = None,
    ) -> None:
        """``owners``: e-agent car -> the sender-id prefix of the node allowed to drive it
        (None: the first sender that commands the car in a trial; ``IN_PROCESS``: only commands
        handled with ``in_process=True``, the e-agents the runner's own process plays).  ``instances``: play these
        trials in order (``--instances``: the same trials for every team) instead of drawing them;
        a duration or spawn poses they lack are drawn from the configuration and the seed."""
        if clock not in ("realtime", "lockstep"):
            raise ValueError(f"clock must be realtime or lockstep, got {clock!r}")
        if not 0 < period <= 1:
            raise ValueError(f"period must be in (0, 1] s, got {period!r}")
        self.conf, self.seed, self.clock = conf, int(seed), clock
        self.instances = list(instances) if instances is not None else None
        if self.instances is not None and not self.instances:
            raise ValueError("instances must not be empty")
        self.number_trials = conf.number_trials if number_trials is None else number_trials
        if self.number_trials is None and self.instances is not None:
            self.number_trials = len(self.instances)
        self.period_ns = round(period * 1e9)
        self.command_timeout_ns = round(command_timeout * 1e9)
        self.completed = 0
        self._drawn = 0
        self.phase = Phase.READY
        self.trial: _Trial | None = None
        self.geometry: LaneGeometry | None = None
        self.owners = dict(owners or {})
        self._last_end_wall_ns: int | None = None
        # lockstep: the answers the ended trial's controller still owes (late answers however late)
        self._owed = OwedAnswers()
        self._sim_floor_ns = 0  # simulated time never runs backwards, across trials too

    def _current(self) -> _Trial:
        """The trial on offer or in play (every phase but FINISHED has one, once begun)."""
        if self.trial is None:
            raise RuntimeError(f"no trial in phase {self.phase.value}")
        return self.trial

    # -- trials ------------------------------------------------------------------
    def begin(self, now_ns: int) -> list[Event]:
        """Draw the first trial and publish its instance (or finish at once for 0 trials)."""
        if self.number_trials == 0:
            self.phase = Phase.FINISHED
            return []
        return self._new_trial(now_ns)

    def _new_trial(self, now_ns: int, same: _Trial | None = None) -> list[Event]:
        if same is None:
            number = self._drawn
            self._drawn += 1
            tseed = trial_seed(self.seed, number)
            draw = draw_trial(self.conf, tseed)
            inst, duration = draw.instance, draw.duration
            if self.instances is not None:  # listed: cycled when there are more trials than instances
                listed = self.instances[number % len(self.instances)]
                inst, duration = listed.instance, listed.duration or duration
            cars = [EGO] + [a.name for a in inst.e_agents]
            self.geometry = LaneGeometry(inst.rnd, inst.vehicle.width)
            if inst.spawn is not None and set(inst.spawn) == set(cars):
                poses = np.array([inst.spawn[c] for c in cars], dtype=float)
            else:
                goals = inst.rnd.to_world(np.array(inst.goals, dtype=float).reshape(-1, 2))
                poses = spawn_poses(self.geometry, inst.vehicle, len(cars), np.random.default_rng([tseed, 1]),
                                    first_away_from=(goals, inst.intersection_radius))
            inst = replace(inst, spawn={c: (float(p[0]), float(p[1]), float(p[2])) for c, p in zip(cars, poses, strict=True)})
        else:
            number, tseed, inst, duration, cars = same.number, same.seed, same.instance, same.duration, same.cars
            spawn = inst.spawn or {}  # set when the trial was first drawn
            poses = np.array([spawn[c] for c in cars], dtype=float)
        n = len(cars)
        self.trial = _Trial(
            number=number, seed=tseed, instance=inst, duration=duration, cars=cars, poses=poses,
            instance_ns=now_ns, available_ns=now_ns if same is None else same.available_ns,
            restarts=0 if same is None else same.restarts + 1,
            u=np.zeros(n), omega=np.zeros(n), last_cmd_ns=np.full(n, -(2**62), dtype=np.int64),
        )
        self.phase = Phase.READY
        return [
            Publish(INSTANCE, ProblemInstanceJSON(Time.from_ns(now_ns), self.instance_json())),
            Log("info", f"trial {number} ready: {inst.rnd.shape[0]}x{inst.rnd.shape[1]} network, "
                        f"{len(inst.goals)} goals, {n - 1} e-agents"),
        ]

    def _trial_period_ns(self, t: _Trial) -> int:
        return self.period_ns

    def _controller_commands(self, t: _Trial) -> int:
        return t.ego_commands

    def instance_json(self) -> str:
        import json

        return json.dumps(self._current().instance.to_dict())

    # -- mode service -------------------------------------------------------------
    def handle_mode(self, mode: int, now_ns: int, sender: str | None = None,
                    offered: frozenset[Mode] = ORGANISER_MODES) -> tuple[bool, list[Event]]:
        """A mode request from `sender`; ``offered`` is what the key it came on serves: the
        controller's key (CONTROLLER_MODES) READY and START only, RESET and RESTART are the organiser's."""
        asked, refused = Mode.parse(mode, OFFERED_MODES & offered)
        if asked is None:
            kind = "mode_refused"
            if Mode.parse(mode, OFFERED_MODES)[0] is not None:
                refused += f" on the controller's key; RESET and RESTART are served on {ORGANISER_MODE}"
                kind = "organiser_mode_refused"
            return False, [Log("warning", refused, kind=kind)]
        p, t = self.phase, self.trial
        if asked is Mode.READY:
            return p is Phase.READY and t is not None, []  # None: the first instance is not out yet
        if asked is Mode.START:
            if p is not Phase.READY or t is None:
                return False, [Log("warning", f"START refused in phase {p.value}", kind="start_refused")]
            t.controller = sender
            t.start_wall_ns = now_ns
            start_ns = t.start_ns = t.last_stamp_ns = max(now_ns, self._sim_floor_ns)
            self.phase = Phase.RUNNING
            sec, nsec = Time.from_ns(start_ns).as_pair()
            t.rows.append(sec, nsec, self._row(t))
            return True, [Log("info", f"trial {t.number} started {(now_ns - t.available_ns) / 1e9:.3f} s "
                                      f"after its instance by {sender or 'an anonymous controller'}")
                          ] + self._state_events(start_ns)
        return restart_or_reset(self, asked, now_ns)

    # -- commands ----------------------------------------------------------------
    def reject(self, car: str, now_ns: int, reason: str, detail: str, payload: bytes | None = None,
               sender: str | None = None) -> list[Event]:
        """Record a rejected command in the trial it arrived in (the next one between trials)."""
        return record_rejection(self.trial, f"command of {car} rejected ({reason}): {detail}", reason, {
            "time": Time.from_ns(self._sim_now(now_ns)).as_pair(), "wall_time": Time.from_ns(now_ns).as_pair(),
            "car": car, "reason": reason, "detail": detail, "sender": sender}, payload)

    def handle_velocity(self, car: str, cmd: Twist, now_ns: int, sender: str | None = None,
                        received_ns: int | None = None, in_process: bool = False) -> list[Event]:
        """A command of `car` from `sender`, handled at wall time `now_ns` (received at
        `received_ns`, before it waited for the node's lock); `in_process`: computed in this
        process (not off the bus), by an e-agent the runner plays itself."""
        return self.handle_velocities((car,), (cmd,), now_ns, sender, received_ns, in_process)

    def handle_velocities(self, cars: Sequence[str], cmds: Sequence[Twist], now_ns: int, sender: str | None = None,
                          received_ns: int | None = None, in_process: bool = False) -> list[Event]:
        """`handle_velocity` of each (car, command) in turn, the same events and records, in one call
        (the hosted e-agents' commands of a state: the phase, the trial and the time looked up once;
        no command changes them)."""
        return self._handle_components(cars, [(c.linear.x, c.linear.y, c.linear.z, c.angular.x, c.angular.y,
                                                c.angular.z) for c in cmds], now_ns, sender, received_ns, in_process)

    def handle_planar(self, cars: Sequence[str], commands: Sequence[tuple[float, float]], now_ns: int,
                      sender: str | None = None, received_ns: int | None = None,
                      in_process: bool = False) -> list[Event]:
        """`handle_velocities` of the commands ``messages.twist(u, omega)`` given as the pairs (u, omega),
        the same events and records: what the e-agents played in this process answer, without a
        message object built per command."""
        return self._handle_components(cars, [(float(u), 0.0, 0.0, 0.0, 0.0, float(w)) for u, w in commands], now_ns,
                                       sender, received_ns, in_process)

    def _handle_components(self, cars: Sequence[str], cmds: Sequence[tuple[float, float, float, float, float, float]],
                           now_ns: int, sender: str | None, received_ns: int | None, in_process: bool) -> list[Event]:
        """`handle_velocities` of the commands' six components (linear x y z, angular x y z)."""
        p = self.phase
        if p is Phase.FINISHED:
            return [Log("debug", f"command of {car} ignored: the run has finished") for car in cars]
        t = self._current()
        received = now_ns if received_ns is None else received_ns
        inst = t.instance
        umax, omega_max = inst.umax, inst.omega_max
        sim_ns: int | None = None
        isfinite = math.isfinite  # component by component: a list and map per command cost more (every car, every step)
        events: list[Event] = []
        # what no command of the call changes, looked up once (ten e-agents' commands every state)
        overtaken = received_ns is not None and t.start_wall_ns is not None and received_ns < t.start_wall_ns
        not_this_trial = p is Phase.READY or overtaken  # (overtaken: by the START)
        index, held_u, held_omega, held_ns, answered = t.index, t.u, t.omega, t.last_cmd_ns, t.answered
        for car, cmd in zip(cars, cmds, strict=True):
            k = index(car)
            if k is None:
                events += self.reject(car, now_ns, "not_in_trial", f"{car!r} is not a car of this trial {t.cars}",
                                      sender=sender)
                continue
            if not_this_trial:
                if self._answers_ended_trial(sender, received, max(4 * self.period_ns, LATE_ANSWER_WINDOW_NS),
                                             car == EGO):
                    events += record_late_answer(t, f"a command of {car} answering the ended trial: not applied")
                elif p is Phase.READY:
                    events += self.reject(car, now_ns, "before_start", "a command arrived before START", sender=sender)
                else:
                    events += self.reject(car, now_ns, "stale", "received before this trial's START was handled",
                                          sender=sender)
                continue
            foreign = self._foreign(t, car, sender, in_process)
            if foreign:
                events += self.reject(car, now_ns, "foreign", foreign, sender=sender)
                continue
            if car == EGO:
                t.ego_commands += 1
            lx, ly, lz, ax, ay, az = cmd
            if not (isfinite(lx) and isfinite(ly) and isfinite(lz) and isfinite(ax) and isfinite(ay) and isfinite(az)):
                events += self.reject(car, now_ns, "not_finite", f"command {list(cmd)} holds NaN or infinity",
                                      sender=sender)
                continue
            if sim_ns is None:
                sim_ns = self._sim_now(now_ns)
            # clamp_inputs' clipping on two floats (numpy on scalars cost more than the rest of a command)
            u = min(max(lx, -umax), umax)
            omega = min(max(az, -omega_max), omega_max)
            if u != lx or omega != az:
                self._violation(t, car, sim_ns, "input_bounds", [lx, az],
                                [float(u), float(omega)], f"|u| <= {umax}, |omega| <= {omega_max}")
            if ly != 0 or lz != 0 or ax != 0 or ay != 0:
                self._violation(t, car, sim_ns, "ignored_components", list(cmd), [float(u), float(omega)],
                                "a unicycle has only linear.x and angular.z")
            held_u[k], held_omega[k], held_ns[k] = float(u), float(omega), sim_ns
            answered.add(car)
        return events

    def _senders(self, t: _Trial) -> set[str | None]:
        return {t.controller, *t.owners.values()}  # (the e-agents' nodes that drove a car in it)

    def _foreign(self, t: _Trial, car: str, sender: str | None, in_process: bool = False) -> str:
        """Why `sender` may not drive `car` in this trial ("" when it may); binds an e-agent car."""
        if self.owners.get(car) == IN_PROCESS and not in_process:
            # an attachment is only a claim (the maestro's own identity is in its liveliness token):
            # a car played in this process takes no command off the bus, whoever it says it is from
            return f"{car} is played by the maestro's own process: no command on the bus drives it"
        if car == EGO:
            if sender == t.controller:
                return ""
            if t.controller is None:
                return f"the trial was started by an anonymous controller; {sender} is not it"
            return f"the trial's controller is {t.controller} (it sent START), not {sender or 'an anonymous sender'}"
        if car in t.owners:
            owner = t.owners[car]
            return "" if sender == owner else f"{car} is driven by {owner or 'an anonymous sender'} in this trial"
        prefix = self.owners.get(car)
        if prefix is not None and prefix != IN_PROCESS and not (sender or "").startswith(prefix):
            return f"{car} is driven only by its e-agent node ({prefix}...), not {sender or 'an anonymous sender'}"
        t.owners[car] = sender
        return ""

    def _violation(self, t: _Trial, car: str, sim_ns: int, kind: str, value: list, applied: list, rule: str) -> None:
        tally(t.violations, t.violation_counts, kind, {"kind": kind, "car": car, "time": Time.from_ns(sim_ns).as_pair(),
                                                       "value": value, "applied": applied, "rule": rule})

    def _sim_now(self, now_ns: int) -> int:
        """Simulated time at wall time `now_ns`: wall time in real time, the last state's stamp in
        lockstep; before START, the time a START asked now would begin the trial at."""
        t = self.trial
        if self.clock == "realtime":
            return now_ns
        if t is None or t.start_ns is None:
            return max(now_ns, self._sim_floor_ns)
        return t.start_ns + t.steps * self.period_ns

    @property
    def all_answered(self) -> bool:
        """Lockstep: every car has sent a command since the last state."""
        t = self.trial
        return self.phase is Phase.RUNNING and t is not None and len(t.answered) == len(t.cars)

    ready_to_step = all_answered

    @property
    def controller_answered(self) -> bool:
        """Lockstep: the ego car's controller has commanded it since the last state."""
        return self.phase is Phase.RUNNING and self.trial is not None and EGO in self.trial.answered

    # -- time --------------------------------------------------------------------
    def next_step_ns(self) -> int | None:
        if self.phase is not Phase.RUNNING:
            return None
        t = self._current()
        return t.started_ns() + (t.steps + 1) * self.period_ns

    def wait_deadline_ns(self) -> None:
        """No phase between START and play: nothing to wait for."""
        return None

    def expire(self, now_ns: int) -> list[Event]:
        return []

    def step(self, actual_ns: int | None = None, wall_ns: int | None = None, budget_expired: bool = False) -> list[Event]:
        """Apply every car's held command over one period and publish the new state."""
        if self.phase is not Phase.RUNNING:
            return []
        t = self._current()
        k = t.steps + 1
        stamp_ns = t.started_ns() + k * self.period_ns
        fresh = (stamp_ns - self.period_ns) - t.last_cmd_ns <= self.command_timeout_ns
        if not fresh.all():  # a command timed out: it decays to zero (the held ones stay as they are)
            t.u, t.omega = np.where(fresh, t.u, 0.0), np.where(fresh, t.omega, 0.0)
        # the held inputs of this step (copies: the next commands overwrite t.u and t.omega in place)
        u, omega = t.u.copy(), t.omega.copy()
        t.poses = step(t.poses, u, omega, self.period_ns / 1e9)
        t.steps = k
        t.last_stamp_ns = stamp_ns
        t.answered = set()
        if budget_expired:
            t.budget_expired += 1
        if actual_ns is not None:
            t.lateness_ns.append(actual_ns - stamp_ns)
        wall = actual_ns if actual_ns is not None else wall_ns
        if wall is not None:
            t.first_wall_ns = wall if t.first_wall_ns is None else t.first_wall_ns
            t.last_wall_ns = wall
        sec, nsec = Time.from_ns(stamp_ns).as_pair()
        t.rows.append(sec, nsec, self._row(t, u, omega))
        last = k * self.period_ns >= t.duration * 1_000_000_000
        events = self._state_events(stamp_ns, u, omega, last)
        if last:
            events += self._end_trial(stamp_ns, "duration", wall_ns=wall)
        return events

    def _row(self, t: _Trial, u: np.ndarray | None = None, omega: np.ndarray | None = None) -> np.ndarray:
        row = np.zeros((len(t.cars), 5))  # per car u, omega, x, y, theta (np.column_stack's layout, cheaper)
        if u is not None:
            row[:, 0] = u
        if omega is not None:
            row[:, 1] = omega
        row[:, 2:] = t.poses
        return row.ravel()

    def _state_events(self, stamp_ns: int, u: np.ndarray | None = None, omega: np.ndarray | None = None,
                      last: bool = False) -> list[Event]:
        t = self._current()
        n = len(t.cars)
        header = Header(Time.from_ns(stamp_ns))
        poses = pose_msgs(t.poses)
        if u is None or omega is None:
            u = np.zeros(n) if u is None else u
            omega = np.zeros(n) if omega is None else omega
        # plain floats from tolist (twist's float() of each is a no-op on them)
        twists = [Twist(Vector3(a, 0.0, 0.0), Vector3(0.0, 0.0, b)) for a, b in zip(u.tolist(), omega.tolist(),
                                                                                      strict=True)]
        events: list[Event] = [Publish(MODEL_STATES, ModelStates(header, list(t.cars), poses, twists, last))]
        odom_header = Header(header.stamp, "odom")  # one for every car's odometry (messages are immutable)
        for (key, frame), pose, tw in zip(t.odometry_names, poses, twists, strict=True):
            events.append(Publish(key, Odometry(odom_header, frame, PoseWithCovariance(pose), TwistWithCovariance(tw))))
        return events

    # -- record ------------------------------------------------------------------
    def _record(self, t: _Trial, reason: str) -> dict:
        rec: dict[str, Any] = {
            "duration": t.duration,
            "instance_time": Time.from_ns(t.instance_ns).as_pair(),
            "problem_instance": t.instance.to_dict(),
            "seed": self.seed,
            "trial_seed": t.seed,
            "instance_number": t.number,
            "clock": self.clock,
            "period": self.period_ns / 1e9,
            "cars": list(t.cars),
            "trajectory_columns": trajectory_columns(t.cars),
        }
        if t.start_ns is not None and t.start_wall_ns is not None:  # set together by START
            rec["start_time"] = Time.from_ns(t.start_ns).as_pair()
            rec["start_request_time"] = Time.from_ns(t.start_wall_ns).as_pair()
            # from the first moment the instance was available: a restart does not reset it
            rec["time_to_begin_s"] = (t.start_wall_ns - t.available_ns) / 1e9
            rec["controller"] = t.controller
            rec["e_agent_senders"] = dict(t.owners)
            rec["trajectory"] = t.rows
        if t.restarts:
            rec["restarts"] = t.restarts  # this is the instance's attempt number restarts + 1
            rec["instance_available_time"] = Time.from_ns(t.available_ns).as_pair()
        rec.update(
            end_reason=reason,
            time_base=TIME_BASE,
            steps=t.steps,
            rejected_inputs=t.rejected,
            rejected_input_counts=dict(t.rejected_counts),
            late_answers=t.late_answers,
            violations=t.violations,
            violation_counts=dict(t.violation_counts),
        )
        if self.clock == "lockstep":
            rec["step_budget_expired"] = t.budget_expired
            if t.first_wall_ns is not None and t.last_wall_ns is not None and t.last_wall_ns > t.first_wall_ns:
                rec["lockstep_steps_per_s"] = (t.steps - 1) / ((t.last_wall_ns - t.first_wall_ns) / 1e9)
        if t.lateness_ns:
            rec["step_timing"] = timing_stats(t.lateness_ns, self.period_ns)
        return rec

