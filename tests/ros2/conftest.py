"""The ROS 2 environment of the bridge's tests: .venv-ros2 (`make ros2`), DDS kept on this machine."""

from __future__ import annotations

import functools
import os
import subprocess
import sys
from pathlib import Path

import pytest

from fmrc.bus import wait_for_endpoint
from fmrc.launch import stop_process

from ..conftest import REPO, start

# the ROS 2 environment of `make ros2` in this tree, or another one named by FMRC_ROS2_PYTHON (as `fmrc run`
# --controller ros2 reads it): a worktree can use the main checkout's instead of building its own
ROS_PYTHON = Path(os.environ.get("FMRC_ROS2_PYTHON") or REPO / ".venv-ros2" / "bin" / "python")


@functools.cache
def ros2_missing() -> str | None:
    """Why the ROS 2 tests cannot run here, or None."""
    if not ROS_PYTHON.exists():
        return f"the ROS 2 environment is not set up ({ROS_PYTHON} missing): run `make ros2`"
    check = subprocess.run([str(ROS_PYTHON), "-c", "import rclpy, dynamaestro.msg, fmrc.bridge_ros.bridge"],
                           capture_output=True, text=True, timeout=60, cwd=REPO,
                           env={**os.environ, "PYTHONPATH": str(REPO)})
    if check.returncode != 0:
        return f"the ROS 2 environment is broken (run `make ros2` again): {check.stderr.strip().splitlines()[-1:]}"
    return None


_domains_taken = [0]  # ROS domains this process has given its tests so far


def _own_ros_domain() -> int:
    """A ROS domain no test running beside this one uses: xdist worker k of N gives its tests domains
    1 + k, 1 + k + N, 1 + k + 2N, ... (once it was derived from the test's free port, and two tests
    whose ports were equal modulo 100 played in each other's domain)."""
    worker = int(os.environ.get("PYTEST_XDIST_WORKER", "gw0").removeprefix("gw") or 0)
    workers = max(1, int(os.environ.get("PYTEST_XDIST_WORKER_COUNT", "1")))
    k = _domains_taken[0]
    _domains_taken[0] += 1
    return 1 + (worker + workers * k) % (100 - 100 % workers)


@pytest.fixture
def ros_env(tmp_path, monkeypatch):
    """DDS discovery on loopback only, logs under tmp_path, a ROS domain of this test's own (tests in
    parallel do not hear each other, nor the one before on the same worker)."""
    reason = ros2_missing()
    if reason:
        pytest.skip(reason)
    env = {"ROS_AUTOMATIC_DISCOVERY_RANGE": "LOCALHOST", "ROS_LOG_DIR": str(tmp_path / "ros-logs"),
           "ROS_DOMAIN_ID": str(_own_ros_domain()), "PYTHONPATH": str(REPO), "RCUTILS_COLORIZED_OUTPUT": "0"}
    for name, value in env.items():
        monkeypatch.setenv(name, value)
    return env


class Procs:
    """Processes of one test, each stopped by its PID at the end."""

    def __init__(self, tmp_path: Path):
        self.tmp_path, self.procs = tmp_path, []

    def ros(self, name: str, argv: list[str]) -> subprocess.Popen:
        """``.venv-ros2/bin/python ARGV``, its output in tmp_path/NAME.log."""
        proc = start([str(ROS_PYTHON), *argv], self.tmp_path / f"{name}.log")
        self.procs.append(proc)
        return proc

    def fmrc(self, name: str, argv: list[str]) -> subprocess.Popen:
        proc = start([sys.executable, "-m", "fmrc", *argv], self.tmp_path / f"{name}.log")
        self.procs.append(proc)
        return proc

    def bridge(self, endpoint: str, *args: str) -> subprocess.Popen:
        return self.ros("bridge", ["-m", "fmrc", "bridge", "ros2", "--connect", endpoint, *args])

    def log(self, name: str) -> str:
        path = self.tmp_path / f"{name}.log"
        return path.read_text() if path.exists() else ""

    def stop(self) -> None:
        for proc in reversed(self.procs):
            stop_process(proc, grace=5)


@pytest.fixture
def procs(ros_env, tmp_path):
    p = Procs(tmp_path)
    yield p
    p.stop()


@pytest.fixture
def ros_router(ros_env, endpoint, procs):
    procs.fmrc("router", ["router", "--listen", endpoint])
    assert wait_for_endpoint(endpoint, timeout=30), procs.log("router")
    return endpoint
