"""Starting a set of nodes as processes, and ending every one of them by its PID.

Each child gets its own process group, so a Ctrl-C in the terminal reaches the
launcher only; the launcher then asks each child to stop (SIGINT, then SIGTERM,
then SIGKILL), newest first, so that the router goes last.
"""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from dataclasses import dataclass


@dataclass
class Child:
    name: str
    proc: subprocess.Popen

    @property
    def pid(self) -> int:
        return self.proc.pid


class Launcher:
    def __init__(self, env: dict[str, str] | None = None, log_dir: str | None = None):
        self.children: list[Child] = []
        self.env = {**os.environ, **(env or {})}
        self.log_dir = log_dir

    def start(self, name: str, argv: list[str]) -> Child:
        stderr = None
        if self.log_dir:
            os.makedirs(self.log_dir, exist_ok=True)
            stderr = open(os.path.join(self.log_dir, f"{name}.log"), "ab")
        proc = subprocess.Popen(
            argv, env=self.env, stdin=subprocess.DEVNULL, stdout=stderr or subprocess.DEVNULL,
            stderr=stderr, start_new_session=True,
        )
        child = Child(name, proc)
        self.children.append(child)
        return child

    def python(self, name: str, module: str, args: list[str]) -> Child:
        return self.start(name, [sys.executable, "-m", module, *args])

    def dead(self) -> list[Child]:
        return [c for c in self.children if c.proc.poll() is not None]

    def stop_all(self, grace: float = 5.0) -> None:
        for child in reversed(self.children):
            stop_process(child.proc, grace)


def stop_process(proc: subprocess.Popen, grace: float = 5.0) -> int | None:
    """SIGINT, then SIGTERM, then SIGKILL, waiting ``grace`` seconds between each."""
    for sig in (signal.SIGINT, signal.SIGTERM, signal.SIGKILL):
        if proc.poll() is not None:
            break
        try:
            os.kill(proc.pid, sig)
        except ProcessLookupError:
            break
        try:
            proc.wait(timeout=grace)
        except subprocess.TimeoutExpired:
            continue
    return proc.poll()


def wait_any(children: list[Child], timeout: float | None = None) -> Child | None:
    """The first child that exits (polling; children are few)."""
    deadline = None if timeout is None else time.monotonic() + timeout
    while deadline is None or time.monotonic() < deadline:
        for c in children:
            if c.proc.poll() is not None:
                return c
        time.sleep(0.05)
    return None
