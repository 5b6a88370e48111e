"""What every domain's controller SDK (``<domain>/client.py``) does alike: bounded waits on the
runner's mode service, so that a controller never waits for ever for a runner that died, and a
policy thread that acts on the newest state only."""

from __future__ import annotations

import logging
import threading
import time
from collections.abc import Callable
from typing import Generic, TypeVar

from .bus import Bus, BusError
from .msgs import Mode, ModeReply, ModeRequest

log = logging.getLogger("fmrc.controller")

T = TypeVar("T")


class Newest(Generic[T]):
    """A one-message mailbox between Zenoh's callback threads (which must never block) and the
    policy's own thread: a new message replaces the one not yet taken, so a slow policy acts on
    the newest state, never on a backlog of stale ones."""

    def __init__(self) -> None:
        self._cv = threading.Condition()
        self._msg: T | None = None

    def put(self, msg: T) -> None:
        with self._cv:
            self._msg = msg
            self._cv.notify()

    def clear(self) -> None:
        with self._cv:
            self._msg = None

    def take(self) -> T:
        """The newest message, waiting for one; it is gone from the mailbox afterwards."""
        with self._cv:
            while self._msg is None:
                self._cv.wait()
            msg, self._msg = self._msg, None
            return msg


def act_on_newest(mailbox: Newest[T], act: Callable[[T], None], name: str) -> threading.Thread:
    """Start a daemon thread that calls ``act`` on each message taken from ``mailbox``; a failing
    ``act`` (a policy's bug, a closing bus) is logged and does not end the thread."""

    def loop() -> None:
        while True:
            msg = mailbox.take()
            try:
                act(msg)
            except Exception:
                log.exception("acting on %s failed", type(msg).__name__)

    thread = threading.Thread(target=loop, name=name, daemon=True)
    thread.start()
    return thread


# A runner that has never answered yet may still be starting (a loaded machine imports slowly):
# it gets this long before the controller gives up; one that answered before, ``give_up_after``.
FIRST_CONTACT_S = 60.0
_heard_a_runner = False


def wait_ready(ready: Callable[[], bool], give_up_after: float) -> bool:
    """Ask ``ready()`` (the mode service's READY) until it says true; False once it has raised
    BusError (no answer) for ``give_up_after`` seconds in a row (FIRST_CONTACT_S before this
    process first heard a runner): the runner is gone."""
    global _heard_a_runner
    silent_since = time.monotonic()
    while True:
        try:
            answer = ready()
            _heard_a_runner = True
            if answer:
                return True
            silent_since = time.monotonic()  # it answers, just not ready yet
        except BusError as exc:
            if time.monotonic() - silent_since > (give_up_after if _heard_a_runner else FIRST_CONTACT_S):
                log.info("runner gone (%s); stopping", exc)
                return False
        time.sleep(0.02)


def ask_start(start: Callable[[], bool], began: threading.Event, wait_s: float = 5.0) -> bool:
    """Whether the trial began after ``start()`` (START on the mode service).  When its reply is lost
    or late (BusError: a loaded machine), the trial may have begun all the same: ``began`` (set by
    the trial's first message, cleared before START) tells within ``wait_s``; a controller must
    neither die of a lost reply nor leave a trial that began to run without it."""
    try:
        return start()
    except BusError as exc:
        started = began.wait(wait_s)
        log.warning("START got no answer (%s); the trial %s", exc,
                    "began all the same" if started else "did not begin: asking again")
        return started


# the runner has said READY (a new trial on offer) this long without the trial's end arriving:
# the end was lost; anything published before the first such answer has long arrived by then, so
# a late end cannot come after the next START and end that trial instead
READY_WITHOUT_END_S = 1.0


def wait_trial_over(over: threading.Event, ping: Callable[[], object], give_up_after: float) -> bool:
    """Wait for ``over`` (the trial's end); False if ``ping()`` (READY during a trial: side-effect
    free, the runner answers false and records nothing) raised BusError for ``give_up_after``
    seconds in a row first: the runner died mid-trial.  A runner that answers true (ready for
    the next trial) for READY_WITHOUT_END_S ends the wait too: the trial's end message was lost,
    and a controller waiting for it for ever would stall the session."""
    silent_since = time.monotonic()
    ready_since: float | None = None
    while not over.wait(0.5):
        try:
            ready = ping()
            silent_since = time.monotonic()
        except BusError as exc:
            if time.monotonic() - silent_since > give_up_after:
                log.info("runner gone mid-trial (%s); stopping", exc)
                return False
            continue
        if ready is not True:
            ready_since = None
        elif ready_since is None:
            ready_since = time.monotonic()
        elif time.monotonic() - ready_since >= READY_WITHOUT_END_S:
            log.warning("the trial's end never arrived, but the runner offers the next trial: going on")
            return True
    return True


class RunnerClient:
    """What every SDK client holds of its runner: the mode service (``mode_key``), the count of
    trials played, the event of a trial's end and the bounded waits on the runner."""

    def __init__(self, bus: Bus, mode_key: str, give_up_after: float = 5.0) -> None:
        self.bus, self.mode_key, self.give_up_after = bus, mode_key, give_up_after
        self.trials_done = 0
        self._trial_over = threading.Event()  # set by the subclass when the trial's end arrives

    def _mode(self, mode: Mode, timeout: float = 2.0) -> bool:
        """The runner's answer to ``mode``; BusError when it does not answer."""
        return self.bus.call(self.mode_key, ModeRequest(int(mode)), ModeReply, timeout=timeout).result

    def _wait_ready(self) -> bool:
        return wait_ready(lambda: self._mode(Mode.READY), self.give_up_after)

    def _wait_trial_over(self) -> bool:
        return wait_trial_over(self._trial_over, lambda: self._mode(Mode.READY), self.give_up_after)
