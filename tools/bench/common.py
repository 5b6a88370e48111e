"""Helpers of the benchmarks: run a session, watch a process's CPU and memory."""

from __future__ import annotations

import json
import subprocess
import sys
import threading
import time
from pathlib import Path

import psutil

REPO = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(REPO))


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
