"""The shared runner shell (fmrc.runner_shell) driving a tiny pure core on a real Zenoh bus.

The core below is the smallest RunnerCore: a trial is ``steps`` states long, an answer is any
message of the trial's controller.  What is tested is the shell: lockstep stepping from the
answer's callback, the step budget that mode requests never touch, ``lost_after``, the loss of
the controller's liveliness token, the start timeout, and records completed and written on the
main loop's thread, never in a Zenoh callback.
"""

from __future__ import annotations

import threading
import time

from fmrc.bus import BusError
from fmrc.events import Log, Phase, Publish, TrialDone
from fmrc.msgs import Clock, Mode, ModeReply, ModeRequest, Time, TrialSummary
from fmrc.results import ResultsWriter, load
from fmrc.runner_shell import EXIT_NO_START, RunnerShell

STATE, INPUT, MODE, ORGANISER_MODE = "fake/state", "fake/input", "fake/mode", "fake/organiser/mode"
CLOCK, SUMMARY = "fake/clock", "fake/summary"


class Trial:
    def __init__(self) -> None:
        self.controller: str | None = None
        self.steps = self.expired = 0
        self.start_ns = 0
        self.answered = False


class CountingCore:
    def __init__(self, trials: int, steps: int, clock: str = "lockstep", period_ns: int = 50_000_000) -> None:
        self.number_trials, self.completed, self.clock = trials, 0, clock
        self.steps, self.period_ns = steps, period_ns
        self.phase, self.trial = Phase.READY, None

    def _state(self, stamp_ns: int) -> Publish:
        return Publish(STATE, Clock(Time.from_ns(stamp_ns)))

    def begin(self, now_ns):
        self.trial = Trial()
        return []

    def handle_mode(self, mode, now_ns, sender, offered):
        mode = Mode(mode)
        if mode not in offered:
            return False, [Log("warning", f"{mode.name} refused", kind="refused")]
        if mode is Mode.READY:
            return self.phase is Phase.READY, []
        if mode is Mode.START and self.phase is Phase.READY:
            self.trial.controller, self.trial.start_ns, self.phase = sender, now_ns, Phase.RUNNING
            return True, [self._state(now_ns)]
        return False, []

    def handle_input(self, msg, now_ns, sender):
        if self.phase is Phase.RUNNING and sender == self.trial.controller:
            self.trial.answered = True
        return []

    @property
    def ready_to_step(self):
        return self.phase is Phase.RUNNING and self.trial.answered

    controller_answered = ready_to_step

    def next_step_ns(self):
        return self.trial.start_ns + (self.trial.steps + 1) * self.period_ns if self.phase is Phase.RUNNING else None

    def step(self, actual_ns=None, budget_expired=False, wall_ns=None):
        if self.phase is not Phase.RUNNING:
            return []
        t = self.trial
        t.steps += 1
        t.expired += budget_expired
        t.answered = False
        events = [self._state(t.start_ns + t.steps * self.period_ns)]
        return events + (self._end("duration") if t.steps == self.steps else [])

    def wait_deadline_ns(self):
        return None

    def expire(self, now_ns):
        return []

    def controller_lost(self, now_ns, why):
        return self._end("controller_lost", why) if self.phase is Phase.RUNNING else []

    def give_up(self, now_ns, detail):
        self.phase, self.trial = Phase.FINISHED, None
        return [TrialDone({"end_reason": "no_start", "detail": detail})]

    def stop(self, now_ns):
        events = self._end("stopped") if self.phase is Phase.RUNNING else []
        self.phase = Phase.FINISHED
        return events

    def _end(self, reason, detail=""):
        t = self.trial
        self.completed += 1
        done = TrialDone({"end_reason": reason, "detail": detail, "steps": t.steps, "step_budget_expired": t.expired,
                          "controller": t.controller})
        if self.completed >= self.number_trials:
            self.phase, self.trial = Phase.FINISHED, None
        else:
            self.phase, self.trial = Phase.READY, Trial()
        return [done]


class CountingNode(RunnerShell):
    def __init__(self, bus, core, writer, **kw):
        super().__init__(bus, core, writer, __import__("logging").getLogger("fmrc.test_shell"), latched=[STATE],
                         keys=dict(mode=MODE, organiser_mode=ORGANISER_MODE, clock=CLOCK, summary=SUMMARY), **kw)
        bus.subscribe(INPUT, Clock, lambda msg, sender: self.answer(lambda now: core.handle_input(msg, now, sender)),
                      with_sender=True)

    def state_stamp(self, ev):
        return ev.msg.clock if ev.name == STATE else None

    def complete_record(self, record):
        record["written_by"] = threading.current_thread().name  # the main loop's, never a callback's


def serve(bus, tmp_path, core, **kw):
    node = CountingNode(bus, core, ResultsWriter(tmp_path / "results.json", {}), **kw)
    thread = threading.Thread(target=node.run, name="runner-main", daemon=True)
    thread.start()
    return node, thread


def wait_ready(ctl) -> None:
    deadline = time.monotonic() + 30
    while True:
        try:  # the runner's service may not have reached this session through the router yet
            if ctl.call(MODE, ModeRequest(int(Mode.READY)), ModeReply, timeout=5).result:
                break
        except BusError:
            pass
        assert time.monotonic() < deadline
        time.sleep(0.05)


def start(ctl) -> None:
    wait_ready(ctl)
    assert ctl.call(MODE, ModeRequest(int(Mode.START)), ModeReply, timeout=5).result


def poll_ready(ctl, stop: threading.Event) -> None:
    while not stop.is_set():
        try:
            ctl.call(MODE, ModeRequest(int(Mode.READY)), ModeReply, timeout=2)
        except Exception:
            pass
        stop.wait(0.01)


def test_lockstep_steps_on_each_answer_at_once_and_records_are_written_on_the_main_loop(bus_factory, tmp_path):
    runner, ctl = bus_factory("fake_runner"), bus_factory("fake_controller")
    summaries: list[TrialSummary] = []
    ctl.subscribe(SUMMARY, TrialSummary, summaries.append)
    answers = ctl.publisher(INPUT)
    ctl.subscribe(STATE, Clock, answers.put)  # answer every state at once
    node, thread = serve(runner, tmp_path, CountingCore(trials=1, steps=20), step_budget=5.0, lost_after=10.0)
    polling = threading.Event()
    poller = threading.Thread(target=poll_ready, args=(ctl, polling), daemon=True)
    try:
        poller.start()
        wait_ready(ctl)  # (a loaded fresh-clone CI run called before the service had reached this session)
        assert ctl.call(MODE, ModeRequest(int(Mode.RESET)), ModeReply, timeout=5).result is False  # organiser's
        start(ctl)
        thread.join(timeout=60)
        assert not thread.is_alive()
    finally:
        polling.set()
        node.stop_event.set()
    (t,) = load(tmp_path / "results.json")["trials"]
    # 20 answered states, none on the budget although READY was polled all along
    assert t["end_reason"] == "duration" and t["steps"] == 20 and t["step_budget_expired"] == 0, t
    assert t["controller"] == ctl.sender_id and t["written_by"] == "runner-main"
    assert t["bus_blocked_puts"] == 0 and t["bus_blocked_s"] == 0.0 and "bus_blocked_max_s" in t
    deadline = time.monotonic() + 10
    while not summaries and time.monotonic() < deadline:
        time.sleep(0.05)
    assert summaries and summaries[0].end_reason == "duration" and node.exit_code == 0


def test_a_silent_controller_polling_ready_is_lost_after_lost_after_and_no_start_ends_it(bus_factory, tmp_path):
    runner, ctl = bus_factory("fake_runner"), bus_factory("fake_controller")
    # start_timeout also bounds the first START: 4 s, for a loaded machine's first call to reach the runner
    node, thread = serve(runner, tmp_path, CountingCore(trials=2, steps=1000), step_budget=0.1, lost_after=0.5,
                         start_timeout=4.0)
    polling = threading.Event()
    try:
        start(ctl)
        threading.Thread(target=poll_ready, args=(ctl, polling), daemon=True).start()  # polls, never answers
        thread.join(timeout=60)
        assert not thread.is_alive()
    finally:
        polling.set()
        node.stop_event.set()
    lost, no_start = load(tmp_path / "results.json")["trials"]
    # 0.5 s of consecutive 0.1 s budgets: 5 states left unanswered, then the trial ends
    assert lost["end_reason"] == "controller_lost" and "--lost-after" in lost["detail"], lost
    assert lost["steps"] == 5 and lost["step_budget_expired"] == 5
    assert no_start["end_reason"] == "no_start" and "--start-timeout" in no_start["detail"]
    assert node.exit_code == EXIT_NO_START


def test_the_controllers_departure_ends_its_real_time_trial(bus_factory, tmp_path):
    runner, ctl = bus_factory("fake_runner"), bus_factory("fake_controller")
    # 1000 steps of 50 ms: 50 s unless the loss ends the trial
    node, thread = serve(runner, tmp_path, CountingCore(trials=1, steps=1000, clock="realtime"))
    try:
        start(ctl)
        time.sleep(0.5)
        sender = ctl.sender_id
        ctl.close()  # its liveliness token goes with the session
        thread.join(timeout=20)
        assert not thread.is_alive()
    finally:
        node.stop_event.set()
    (t,) = load(tmp_path / "results.json")["trials"]
    assert t["end_reason"] == "controller_lost" and f"fmrc/nodes/{sender}" in t["detail"], t
    assert 0 < t["steps"] < 1000 and t["written_by"] == "runner-main"
