"""Helpers of the benchmarks: run a session, play a policy against the runner core in process,
watch a process's CPU and memory."""

from __future__ import annotations

import json
import subprocess
import sys
import threading
import time
from collections.abc import Collection
from pathlib import Path

import numpy as np
import psutil

REPO = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(REPO))

from fmrc.domains.integrator_chains.client import Policy  # noqa: E402
from fmrc.domains.integrator_chains.instance import ProblemInstance  # noqa: E402
from fmrc.domains.integrator_chains.messages import Vector, VectorStamped  # noqa: E402
from fmrc.domains.integrator_chains.protocol import INSTANCE, STATE  # noqa: E402
from fmrc.domains.integrator_chains.runner import DynamaestroCore, TrialDone  # noqa: E402
from fmrc.events import Publish  # noqa: E402
from fmrc.msgs import Header, Mode, Time  # noqa: E402

SIM_START_NS = 1_700_000_000 * 1_000_000_000  # where the simulated clock of play_in_process starts


def play_in_process(core: DynamaestroCore, policy: Policy, *, late: Collection[int] = (),
                    decision_s: float | None = None, start_ns: int = SIM_START_NS) -> dict:
    """Play the core's next trial with ``policy`` as ``ChainsClient`` does over the bus, the runner
    core itself (the real-time runner's semantics) on a simulated clock; returns the trial's record.

    START at ``start_ns``; the decision (``decide`` and the first input, which the client computes
    before it sends the decision; None sends nothing) arrives ``decision_s`` later (default: the time
    that took here); every later answer arrives at the stamp of the state it answers, except the
    answers to the states numbered in ``late`` (0: the initial state, answered by the decision, never
    late): they arrive just after the next step, which applies what the runner holds then (zero
    input, or an earlier late answer not replaced since)."""
    ok, events = core.handle_mode(Mode.START, start_ns)
    if not ok:
        raise RuntimeError(f"the runner core refused START in phase {core.phase.value}")
    shown = next(e.msg for e in events if isinstance(e, Publish) and e.name == INSTANCE)
    instance = ProblemInstance.from_json(shown.problemjson)
    started = time.perf_counter()
    verdict = policy.decide(instance)
    u = policy.act(instance.Xinit.copy()) if verdict else []
    now = start_ns + round(1e9 * (time.perf_counter() - started if decision_s is None else decision_s))
    deadline = core.wait_deadline_ns()
    if verdict is None or now >= deadline:  # abstained (or too slow): the trial runs out its duration
        events = core.expire(deadline)
    else:
        events = core.handle_input(VectorStamped(Header(shown.stamp), Vector(np.asarray(u, float).tolist())), now)
    held_back, j = None, 0
    while not any(isinstance(e, TrialDone) for e in events):
        if core.next_step_ns() is None:  # not running: the decision was refused; the trial runs out
            events = core.expire(core.wait_deadline_ns())
            continue
        events = core.step()
        if any(isinstance(e, TrialDone) for e in events):
            break
        state = next(e.msg for e in events if isinstance(e, Publish) and e.name == STATE)
        now = state.header.stamp.to_ns()
        if held_back is not None:  # the late answer to the state before, just after this step
            core.handle_input(held_back, now)
            held_back = None
        j += 1
        answer = VectorStamped(Header(state.header.stamp),
                               Vector(np.asarray(policy.act(np.asarray(state.v.point)), float).tolist()))
        if j in late:
            held_back = answer
        else:
            core.handle_input(answer, now)
    return next(e.record for e in events if isinstance(e, TrialDone))


def decision_seconds(record: dict) -> float | None:
    """Seconds from START to the decision in a trial record; None when no decision was sent."""
    if "decision_time" not in record:
        return None
    return (Time(*record["decision_time"]).to_ns() - Time(*record["start_time"]).to_ns()) / 1e9


def chain_instance(n: int, m: int, period: float) -> dict:
    """An instance with one far goal and no obstacles: the controller works every step."""
    box = lambda lo, hi: {"H": sum(([[-1.0 if i == j else 0.0 for i in range(n)], [1.0 if i == j else 0.0 for i in range(n)]]
                                    for j in range(n)), []), "K": sum(([-lo, hi] for _ in range(n)), [])}
    return {"version": 0, "Xinit": [-5.0] * n + [0.0] * (n * (m - 1)),
            "goals": [{"label": "goal_0", **box(4.0, 6.0)}], "obstacles": [],
            "Y": box(-10.0, 10.0), "U": box(-1.0, 1.0), "period": period}


class ProcessWatch:
    """CPU seconds and peak RSS of a process, sampled until stopped."""

    def __init__(self, pid: int, start_after: float = 0.0):
        self.proc = psutil.Process(pid)
        self.peak_rss = 0
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, args=(start_after,), daemon=True)
        self.cpu0 = self.t0 = None
        self.cpu1 = self.t1 = None
        self._thread.start()

    def _run(self, start_after: float) -> None:
        time.sleep(start_after)
        try:
            t = self.proc.cpu_times()
            self.cpu0, self.t0 = t.user + t.system, time.monotonic()
            while not self._stop.wait(0.2):
                self.peak_rss = max(self.peak_rss, self.proc.memory_info().rss)
                t = self.proc.cpu_times()
                self.cpu1, self.t1 = t.user + t.system, time.monotonic()
        except psutil.NoSuchProcess:
            pass

    def stop(self) -> tuple[float, int]:
        """(CPU share of one core, peak RSS bytes)."""
        self._stop.set()
        self._thread.join()
        if self.cpu1 is None:
            return float("nan"), self.peak_rss
        return (self.cpu1 - self.cpu0) / (self.t1 - self.t0), self.peak_rss


def run_session(tmp: Path, instances: list[dict], duration: int, clock: str, controller: str = "example",
                watch_runner: bool = False) -> tuple[dict, tuple[float, int] | None]:
    """`fmrc run integrator-chains` on the given instances; returns (results, runner CPU/mem)."""
    from fmrc.bus import free_tcp_endpoint

    tmp.mkdir(parents=True, exist_ok=True)
    inst_file, conf_file, results = tmp / "instances.json", tmp / "conf.json", tmp / "results.json"
    inst_file.write_text(json.dumps(instances))
    conf_file.write_text(json.dumps({"version": 0, "duration_bounds": [duration, duration]}))
    results.unlink(missing_ok=True)
    argv = [sys.executable, "-m", "fmrc", "run", "integrator-chains", "--listen", free_tcp_endpoint(),
            "--instances", str(inst_file), "--trialconf", str(conf_file), "--clock", clock,
            "--controller", controller, "--results", str(results), "--seed", "1"]
    proc = subprocess.Popen(argv, cwd=REPO, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    watch = None
    if watch_runner:
        runner_pid = find_child(proc.pid, "dynamaestro")
        watch = ProcessWatch(runner_pid, start_after=2.0)
    proc.wait()
    usage = watch.stop() if watch else None
    return json.loads(results.read_text()), usage


def find_child(pid: int, word: str, timeout: float = 20.0) -> int:
    """The pid of a descendant of ``pid`` whose command line contains ``word``."""
    deadline = time.monotonic() + timeout
    parent = psutil.Process(pid)
    while time.monotonic() < deadline:
        for child in parent.children(recursive=True):
            try:
                if word in " ".join(child.cmdline()):
                    return child.pid
            except psutil.NoSuchProcess:
                continue
        time.sleep(0.05)
    raise RuntimeError(f"no process running {word} under {pid}")
