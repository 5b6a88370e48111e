"""Misbehaving integrator-chains controllers (and an organiser), each run as its own process by
test_faults.py:  python -m tests.integrator_chains.misbehaving BEHAVIOUR --connect EP [--trials N]

Every one is an fmrc node (its Bus declares a liveliness token and attaches its identity), except
where a behaviour says otherwise.  What a behaviour learns (mode replies, what it sent) goes to
stdout as JSON lines, for the test to compare with the results file.
"""

from __future__ import annotations

import argparse
import json
import os
import signal
import sys
import threading
import time

from fmrc.bus import Bus, BusConfig, BusError
from fmrc.domains.integrator_chains.lasso import Lasso, LassoStamped, MinimumExecutionTime
from fmrc.domains.integrator_chains.messages import Vector, VectorStamped
from fmrc.domains.integrator_chains.protocol import (
    INPUT,
    INSTANCE,
    LASSO,
    MIN_EXECUTION_TIME,
    MODE,
    ORGANISER_MODE,
    STATE,
)
from fmrc.msgs import Header, Mode, ModeReply, ModeRequest, ProblemInstanceJSON, Time


def say(**what) -> None:
    print(json.dumps(what), flush=True)


class Player:
    """READY/START, the instance, the states: the parts every behaviour shares."""

    def __init__(self, bus: Bus):
        self.bus = bus
        self.input = bus.publisher(INPUT)
        self.instance: ProblemInstanceJSON | None = None
        self.states: list[VectorStamped] = []  # of the trial in progress
        self.trial_over = threading.Event()
        self.got_instance = threading.Event()
        self.on_state = None  # behaviour's hook: (state) -> None
        self.lock = threading.Lock()
        bus.subscribe(INSTANCE, ProblemInstanceJSON, self._instance)
        bus.subscribe(STATE, VectorStamped, self._state)

    def _instance(self, msg: ProblemInstanceJSON) -> None:
        self.instance = msg
        self.got_instance.set()

    def _state(self, msg: VectorStamped) -> None:
        with self.lock:
            if not msg.v.point:
                self.trial_over.set()
                return
            self.states.append(msg)
            hook = self.on_state
        if hook is not None:
            hook(msg)

    def mode(self, m: Mode, key: str = MODE) -> bool | None:
        try:
            return self.bus.call(key, ModeRequest(int(m)), ModeReply, timeout=3.0).result
        except BusError:
            return None

    def start(self, timeout: float = 30.0) -> ProblemInstanceJSON | None:
        """Wait until READY, START, and return the new instance (None: the runner is gone)."""
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            if self.mode(Mode.READY):
                self.got_instance.clear()
                self.trial_over.clear()
                with self.lock:
                    self.states = []
                if self.mode(Mode.START) and self.got_instance.wait(5.0):
                    return self.instance
            time.sleep(0.02)
        return None

    def send(self, point: list[float], stamp: Time) -> None:
        self.input.put(VectorStamped(Header(stamp), Vector(point)))

    def n(self) -> int:
        return len(json.loads(self.instance.problemjson)["Y"]["H"][0])


ZERO = Time(0, 0)


def poll_and_skip(p: Player, trials: int) -> None:
    """Poll READY every 10 ms the whole time; trial 0: answer every other state; later trials:
    answer no state at all after the decision (the budget must still run out, and the
    controller be declared lost)."""
    stop = threading.Event()

    def poll() -> None:
        while not stop.is_set():
            p.mode(Mode.READY)
            time.sleep(0.01)

    threading.Thread(target=poll, daemon=True).start()
    for k in range(trials):
        inst = p.start()
        if inst is None:
            break
        n = p.n()
        p.on_state = (lambda s, n=n: p.send([0.0] * n, s.header.stamp) if len(p.states) % 2 == 0 else None) \
            if k == 0 else None
        p.send([0.0] * n, inst.stamp)
        p.trial_over.wait(60)
    stop.set()


def late_answers(p: Player, trials: int) -> None:
    """Answer every state at once, and send the answer to the last state of each trial again (as
    it would arrive late), with a late 'unrealizable' for that trial and an unstamped input,
    after the next START and before the real decision.  Stale values are 0.9, decisions 0.1."""
    last = None
    for _ in range(trials):
        inst = p.start()
        if inst is None:
            break
        n = p.n()
        if last is not None:
            p.send([0.9] * n, last)
            p.send([], last)
            p.send([0.9] * n, ZERO)
        time.sleep(0.2)
        p.on_state = lambda s, n=n: p.send([0.0] * n, s.header.stamp)
        p.send([0.1] * n, inst.stamp)
        p.trial_over.wait(60)
        p.on_state = None
        with p.lock:
            last = p.states[-1].header.stamp if p.states else inst.stamp


def intruder(p: Player, trials: int) -> None:
    """Never starts a trial: answers every state it sees, once unstamped and once with the state's
    stamp, with 0.777; and sends decisions for every instance it sees; until killed."""
    def hook(s: VectorStamped) -> None:
        n = len(json.loads(p.instance.problemjson)["Y"]["H"][0]) if p.instance else len(s.v.point)
        p.send([0.777] * n, ZERO)
        p.send([0.777] * n, s.header.stamp)

    p.on_state = hook
    seen = None
    while True:
        inst = p.instance
        if inst is not None and inst is not seen:
            seen = inst
            n = p.n()
            p.send([0.777] * n, inst.stamp)
            p.send([0.777] * n, ZERO)
            p.mode(Mode.RESTART)  # on the controller's key: refused
        time.sleep(0.01)


def modes(p: Player, trials: int) -> None:
    """Ask for every organiser command on the controller's key while playing; report the replies."""
    for _ in range(trials):
        inst = p.start()
        if inst is None:
            break
        n = p.n()
        replies = {m.name: p.mode(m) for m in (Mode.RESTART, Mode.RESET, Mode.PAUSE)}
        p.on_state = lambda s: p.send([0.0] * n, s.header.stamp)
        p.send([0.0] * n, inst.stamp)
        time.sleep(0.3)
        replies.update({f"{m.name}_running": p.mode(m) for m in (Mode.PAUSE, Mode.RESTART, Mode.RESET,
                                                                 Mode.UNPAUSE)})
        replies["START_running"] = p.mode(Mode.START)
        say(replies=replies)
        p.trial_over.wait(60)
        p.on_state = None


def organiser_pause_then_die(p: Player, trials: int) -> None:
    """The organiser: once a trial is running, PAUSE it on the organiser key, then die (SIGKILL)."""
    while True:
        with p.lock:
            running = len(p.states) >= 3
        if running:
            say(pause=p.mode(Mode.PAUSE, ORGANISER_MODE), at=time.time_ns())
            os.kill(os.getpid(), signal.SIGKILL)
        time.sleep(0.01)


# malformed inputs the overflow behaviour floods its trial with: all must be counted within the
# trial's 5 s, on a loaded machine too (10 000 once took longer than that to reach the runner)
FLOOD = 3_000


def overflow(p: Player, trials: int) -> None:
    """Inputs that would overflow the state, a lasso too large to keep, an absurd minimum execution
    time, and a flood of malformed inputs."""
    lasso_pub = p.bus.publisher(LASSO)
    min_pub = p.bus.publisher(MIN_EXECUTION_TIME)
    for _ in range(trials):
        inst = p.start()
        if inst is None:
            break
        n = p.n()
        min_pub.put(MinimumExecutionTime(Header(inst.stamp), 1e300))
        p.on_state = lambda s: p.send([1e300] * n, s.header.stamp)
        p.send([1.7e308] * n, inst.stamp)
        time.sleep(0.3)
        width = 1 + len(json.loads(inst.problemjson)["Xinit"]) + n
        lasso_pub.put(LassoStamped(Header(inst.stamp), Lasso(prefix=[[0.0] * width] * 100_001, loop=[[0.0] * width],
                                                            tolerance=0.1)))
        for _ in range(FLOOD):
            p.input.put_bytes(b"{not json")
        say(flood_done=time.time_ns())
        p.trial_over.wait(60)
        p.on_state = None


def bystander(p: Player, trials: int) -> None:
    """Subscribes to the states (the test freezes it with SIGSTOP) and does nothing else."""
    while True:
        time.sleep(1)


BEHAVIOURS = {f.__name__.replace("_", "-"): f for f in
              (poll_and_skip, late_answers, intruder, modes, organiser_pause_then_die, overflow, bystander)}


def main() -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("behaviour", choices=list(BEHAVIOURS))
    ap.add_argument("--connect", required=True)
    ap.add_argument("--listen", action="append", default=[], help="be a peer listening here")
    ap.add_argument("--trials", type=int, default=1)
    args = ap.parse_args()
    bus = Bus(BusConfig(connect=[args.connect], listen=args.listen), f"misbehaving_{args.behaviour.replace('-', '_')}")
    say(identity=bus.sender_id)
    try:
        BEHAVIOURS[args.behaviour](Player(bus), args.trials)
    finally:
        bus.close()
    return 0


if __name__ == "__main__":
    sys.exit(main())
