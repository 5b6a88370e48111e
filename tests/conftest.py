"""Shared test fixtures: real processes on loopback, each test on its own free port."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

from fmrc.bus import Bus, BusConfig, free_tcp_endpoint, wait_for_endpoint
from fmrc.launch import stop_process

REPO = Path(__file__).resolve().parents[1]
SAMPLES = REPO / "tests" / "samples"  # files in the 2016 reference's formats (see its README)


def pytest_collection_modifyitems(items: list[pytest.Item]) -> None:
    """Tests marked `long` first (a stable sort): under xdist no worker then starts one of them
    while the others have run out of tests."""
    items.sort(key=lambda item: item.get_closest_marker("long") is None)


def fixture_path(name: str) -> Path:
    path = SAMPLES / name
    assert path.is_file(), f"sample file {path} is missing from the repository"
    return path


def fmrc_in_process(*args: object) -> str:
    """What `fmrc ARGS` prints, the command line's own code run in this process: for the commands that
    read files (score, stat --checksat), whose runs would otherwise spend most of their time starting
    Python and importing the checker.  Asserts the exit status 0."""
    import contextlib
    import io

    from fmrc.cli import main

    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        status = main([str(a) for a in args])
    assert status == 0, err.getvalue()
    return out.getvalue()


def start(argv: list[str], log: Path | None = None, env: dict[str, str] | None = None) -> subprocess.Popen:
    out = open(log, "ab") if log else subprocess.DEVNULL
    return subprocess.Popen(argv, stdin=subprocess.DEVNULL, stdout=out, stderr=out, cwd=REPO,
                            start_new_session=True, env=env)


def start_trial(bus: Bus, mode_key: str, timeout: float = 20.0) -> bool:
    """Ask START on ``mode_key`` until a runner accepts it (its service may not have reached this
    session yet, or its trial not be on offer yet); whether one did within ``timeout``."""
    import time

    from fmrc.bus import BusError
    from fmrc.msgs import Mode, ModeReply, ModeRequest

    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        try:
            if bus.call(mode_key, ModeRequest(int(Mode.START)), ModeReply, timeout=3.0).result:
                return True
        except BusError:
            pass
        time.sleep(0.05)
    return False


def recorded_trials(path: Path, timeout: float = 30.0) -> list[dict]:
    """The trials of a results file another process is writing, once it holds one: a read that
    catches the writer half-way through a trial (not valid JSON yet) is tried again."""
    import time

    from fmrc.results import ResultsError, load

    deadline = time.monotonic() + timeout
    while True:
        try:
            trials = load(path)["trials"] if path.exists() else []
        except ResultsError:
            trials = []
        if trials or time.monotonic() > deadline:
            return trials
        time.sleep(0.05)


def wait_subscribed(bus: Bus, name: str, timeout: float = 15.0) -> None:
    """Wait until ``bus`` knows of a subscriber matching ``name`` (Zenoh's matching status), so that
    what it puts next is not dropped for want of a known subscriber; a fixed sleep is not enough on
    a loaded machine."""
    import time

    watch = bus.watch_subscribers(name, lambda matching: None)
    deadline = time.monotonic() + timeout
    while not watch.matching:
        assert time.monotonic() < deadline, f"no subscriber of {name} reached {bus.node} within {timeout} s"
        time.sleep(0.01)
    watch.close()


@pytest.fixture
def endpoint() -> str:
    return free_tcp_endpoint()


@pytest.fixture
def router(tmp_path):
    """A `fmrc router` process on a free loopback port, stopped by its PID afterwards.  Its endpoint
    is yielded only once this router says it is ready: two test workers can draw the same free port
    at once, and the one whose router lost it would otherwise see the other's accept connections
    and run its test on the other's bus (nodes of two tests answering each other)."""
    import time

    for attempt in range(5):
        endpoint, log = free_tcp_endpoint(), tmp_path / f"router{attempt or ''}.log"
        proc = start([sys.executable, "-m", "fmrc", "router", "--listen", endpoint], log)
        deadline = time.monotonic() + 30
        while proc.poll() is None and b"router ready" not in log.read_bytes() and time.monotonic() < deadline:
            time.sleep(0.02)
        if proc.poll() is None and b"router ready" in log.read_bytes() and wait_for_endpoint(endpoint, timeout=15):
            break
        stop_process(proc, grace=5)  # lost the port (it exited) or never came up: another port
    else:
        pytest.fail(f"no router came up in 5 attempts: {log.read_text()}")
    yield endpoint
    stop_process(proc, grace=5)


@pytest.fixture
def bus_factory(router):
    """Open client sessions on the router; all are closed at the end of the test."""
    opened: list[Bus] = []

    def make(node: str, namespace: str = "") -> Bus:
        bus = Bus(BusConfig(connect=[router], namespace=namespace), node)
        opened.append(bus)
        return bus

    yield make
    for bus in opened:
        bus.close()
