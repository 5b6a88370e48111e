"""Issue 15: every fmrc process ends within 2 s of SIGTERM or SIGINT, whenever it arrives, and a
`fmrc run` killed with SIGKILL leaves no process (router included) behind.

Each node kind is started many times and signalled at a random instant of its life (while it
imports, joins the bus, catches up, serves), sometimes twice in quick succession (an impatient
Ctrl-C); the test counts the signals it sent and prints the count.
"""

from __future__ import annotations

import os
import random
import signal
import subprocess
import sys
import time
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import psutil
import pytest

from fmrc.bus import free_tcp_endpoint, wait_for_endpoint
from fmrc.bus.session import nodes_at
from fmrc.launch import stop_process

from .conftest import start

pytestmark = pytest.mark.long  # started first under xdist (tests/conftest.py)

EXIT_BOUND_S = 2.0
# the launcher's death reaches its nodes as SIGTERM (PR_SET_PDEATHSIG) all at once: several
# interpreters then shut down together, on a loaded machine more slowly than one signalled node
ORPHANS_EXIT_BOUND_S = 5.0
ROUNDS = int(os.environ.get("FMRC_SIGNAL_ROUNDS", "6"))  # per node kind: half SIGTERM, half SIGINT
LIFE_S = 3.0  # signals land uniformly within this many seconds of the start
FMRC = [sys.executable, "-m", "fmrc"]
# what CPython's site module prints when an exception (here a KeyboardInterrupt turned RuntimeError
# by __set_name__) aborts a .pth line; SWALLOWED lists the lives whose first signal was lost so
SITE_SWALLOWED = "Remainder of file ignored"
SWALLOWED: list[str] = []


def _node_kinds(hub: str, tmp: Path) -> dict:
    """argv of one instance of each kind; runners in namespaces of their own, so that they are not
    a second runner on the bus of the background runners the controllers and helpers talk to."""
    bus = ["--connect", hub, "--listen", "tcp/127.0.0.1:0"]
    return {
        "router": lambda k: [*FMRC, "router", "--listen", free_tcp_endpoint()],
        "dynamaestro": lambda k: [*FMRC, "node", "dynamaestro", "--results", str(tmp / f"ic{k}.json"),
                                  "--namespace", f"sig{k}", *bus],
        "ic-controller": lambda k: [*FMRC, "node", "ic-controller", "reference", *bus],
        "dubins-maestro": lambda k: [*FMRC, "node", "dubins-maestro", "--results", str(tmp / f"dt{k}.json"),
                                     "--namespace", f"sig{k}", *bus],
        "dubins-monitor": lambda k: [*FMRC, "node", "dubins-monitor", *bus],
        "dubins-tracker": lambda k: [*FMRC, "node", "dubins-tracker", *bus],
        "dubins-eagent": lambda k: [*FMRC, "node", "dubins-eagent", "agent0", *bus],
        "dubins-controller": lambda k: [*FMRC, "node", "dubins-controller", "reference", *bus],
        # the launcher: it stops every child of its own before it exits
        "fmrc run": lambda k: [*FMRC, "run", "integrator-chains", "--trials", "50", "--listen", free_tcp_endpoint(),
                               "--results", str(tmp / f"run{k}.json")],
    }


def _signal_rounds(kind: str, argv_of, tmp: Path, seed: int) -> tuple[int, list[str]]:
    """Start ``kind`` ROUNDS times and signal each at a random instant; (signals sent, failures)."""
    rng = random.Random(seed)
    sent, failures = 0, []
    for k in range(ROUNDS):
        sig = (signal.SIGTERM, signal.SIGINT)[k % 2]
        log = tmp / f"{kind}-{k}.log"
        proc = start(argv_of(f"{seed}_{k}"), log)
        time.sleep(rng.uniform(0.0, LIFE_S))
        if proc.poll() is not None:
            failures.append(f"{kind} #{k} exited by itself (code {proc.returncode}) before the signal: "
                            f"{log.read_text()[-800:]}")
            continue
        os.kill(proc.pid, sig)
        sent += 1
        signalled = time.monotonic()
        if rng.random() < 0.5:  # a second signal right after the first (the handler runs again)
            time.sleep(rng.uniform(0.0, 0.05))
            if proc.poll() is None:
                os.kill(proc.pid, sig)
                sent += 1
        try:
            proc.wait(timeout=EXIT_BOUND_S - (time.monotonic() - signalled))
        except (subprocess.TimeoutExpired, ValueError):
            pass
        if proc.poll() is None and sig == signal.SIGINT and SITE_SWALLOWED in log.read_text():
            # CPython 3.11: a Ctrl-C that lands while `site` runs a .pth line (the editable install's
            # finder importing pathlib) inside a class's __set_name__ comes out as a RuntimeError, which
            # `site` prints and ignores: the signal is lost before any fmrc code runs.  A user presses
            # Ctrl-C again (stop_process goes on to SIGTERM); so does the test, and the bound runs anew.
            SWALLOWED.append(f"{kind} #{k}")
            os.kill(proc.pid, sig)
            sent += 1
            signalled = time.monotonic()
            try:
                proc.wait(timeout=EXIT_BOUND_S)
            except subprocess.TimeoutExpired:
                pass
        took = time.monotonic() - signalled
        if proc.poll() is None or took > EXIT_BOUND_S:
            failures.append(f"{kind} #{k} still alive {took:.2f} s after {sig.name}: {log.read_text()[-800:]}")
            stop_process(proc, grace=1)
    return sent, failures


@pytest.fixture(scope="module")
def background(tmp_path_factory):
    """A router with an integrator-chains and a Dubins runner on it, for the controllers and the
    Dubins helper nodes to talk to while they are signalled."""
    tmp = tmp_path_factory.mktemp("background")
    hub = free_tcp_endpoint()
    procs = [start([*FMRC, "router", "--listen", hub], tmp / "router.log")]
    assert wait_for_endpoint(hub, timeout=15)
    bus = ["--connect", hub, "--listen", "tcp/127.0.0.1:0"]
    procs.append(start([*FMRC, "node", "dynamaestro", "--trials", "10000", "--results", str(tmp / "ic.json"), *bus],
                       tmp / "dynamaestro.log"))
    procs.append(start([*FMRC, "node", "dubins-maestro", "--trials", "10000", "--results", str(tmp / "dt.json"),
                        *bus], tmp / "maestro.log"))
    time.sleep(2.0)
    yield hub
    for proc in reversed(procs):
        stop_process(proc, grace=5)


def test_every_node_kind_exits_within_2_s_of_sigterm_or_sigint(background, tmp_path):
    kinds = _node_kinds(background, tmp_path)
    with ThreadPoolExecutor(max_workers=3) as pool:
        outcomes = list(pool.map(lambda item: _signal_rounds(item[1][0], item[1][1], tmp_path, item[0]),
                                 enumerate(kinds.items())))
    sent = sum(n for n, _ in outcomes)
    failures = [f for _, fs in outcomes for f in fs]
    print(f"\n{sent} signals (SIGTERM and SIGINT) to {len(kinds)} node kinds x {ROUNDS} lives; "
          f"{len(failures)} failures; first SIGINT lost in Python's start-up (site): {SWALLOWED or 'none'}")
    assert not failures, "\n\n".join(failures)
    assert sent >= len(kinds) * ROUNDS


def _descendants(pid: int) -> list[psutil.Process]:
    try:
        return psutil.Process(pid).children(recursive=True)
    except psutil.NoSuchProcess:
        return []


def test_fmrc_run_killed_with_sigkill_leaves_nothing_behind(tmp_path):
    rng = random.Random(15)
    kills, with_children = 0, 0
    for k in range(4):
        hub = free_tcp_endpoint()
        proc = start([*FMRC, "run", "integrator-chains", "--controller", "reference", "--trials", "50",
                      "--listen", hub, "--results", str(tmp_path / f"run{k}.json")], tmp_path / f"run{k}.log")
        # from the router's start (the launcher's first child) to trials being played
        time.sleep(rng.uniform(0.5, 5.0))
        children = _descendants(proc.pid)
        with_children += bool(children)
        os.kill(proc.pid, signal.SIGKILL)
        kills += 1
        killed = time.monotonic()
        proc.wait(timeout=10)
        _, alive = psutil.wait_procs(children, timeout=ORPHANS_EXIT_BOUND_S)
        left = [f"{p.pid} {p.name()}" for p in alive if p.is_running()]
        for p in alive:
            p.kill()
        assert not left, f"alive {time.monotonic() - killed:.2f} s after the launcher's SIGKILL: {left}"
        while nodes_at(hub) is not None and time.monotonic() - killed < ORPHANS_EXIT_BOUND_S:
            time.sleep(0.05)
        assert nodes_at(hub) is None, f"{hub} still served {ORPHANS_EXIT_BOUND_S} s after the launcher's SIGKILL"
    print(f"\n{kills} SIGKILLs of `fmrc run` at random instants ({with_children} with nodes running); "
          "nothing left behind")
    assert with_children >= 2


STUCK = """
import sys, threading
from fmrc.launch import StopFlag
StopFlag().install(exit_within={within})
print("ready", flush=True)
lock = threading.Lock()
lock.acquire()
lock.acquire()  # a main thread stuck for ever: the signal's Python handler runs, the call goes on
"""


@pytest.mark.parametrize("within", [1.0, None])
def test_a_node_stuck_in_a_call_still_exits_within_its_bound_after_a_signal(within, tmp_path):
    """The backstop of every node (NODE_EXIT_BOUND_S): whatever its main thread is stuck in, a
    process that got SIGTERM ends itself; without the bound, the same process would live on."""
    proc = subprocess.Popen([sys.executable, "-c", STUCK.format(within=within)], stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True)
    try:
        assert proc.stdout.readline().strip() == "ready"
        os.kill(proc.pid, signal.SIGTERM)
        if within is None:
            with pytest.raises(subprocess.TimeoutExpired):
                proc.wait(timeout=3)
        else:
            assert proc.wait(timeout=30) == 128 + signal.SIGTERM
            assert "still running 1 s after signal 15: exiting" in proc.stderr.read()
    finally:
        stop_process(proc, grace=1)


OTHER_THREAD = """
import os, signal, sys, threading, time
from fmrc import launch
from fmrc.launch import StopFlag
launch._WAIT_SLICE_S = {slice_s}
stop = StopFlag().install()

def other():  # its mask lets SIGTERM in; "ready" once the main thread waits in select(2) (23, or pselect6)
    while open(f"/proc/self/task/{{os.getpid()}}/syscall").read().split()[0] not in ("23", "270"):
        time.sleep(0.001)
    print("ready", flush=True)
    time.sleep(60)

threading.Thread(target=other, daemon=True).start()
signal.pthread_sigmask(signal.SIG_BLOCK, [signal.SIGTERM])  # so the kernel hands SIGTERM to that thread
print("stopped" if stop.wait(20) else "timed out", flush=True)
"""


@pytest.mark.parametrize("slice_s", [0.1, 1e6])
def test_a_stop_signal_delivered_to_another_thread_still_ends_the_main_threads_wait(slice_s, tmp_path):
    """A process-directed signal may land on any thread that does not block it (Zenoh's, in a
    node); Python's handler then waits for the main thread to come back to the interpreter, which
    a bare ``select`` on the flag's pipe never did: a router lived on after its launcher's SIGKILL
    until its watchdog ended it (fresh-clone CI).  With one endless slice, the old wait, the
    signal is not seen within the bound (the signal is sent once the main thread is in select: one
    sent while it still ran bytecode would be handled there, as a loaded machine once showed)."""
    proc = subprocess.Popen([sys.executable, "-c", OTHER_THREAD.format(slice_s=slice_s)], stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True)
    try:
        assert proc.stdout.readline().strip() == "ready"
        os.kill(proc.pid, signal.SIGTERM)
        signalled = time.monotonic()
        if slice_s < 1:
            assert proc.stdout.readline().strip() == "stopped"
            assert time.monotonic() - signalled < EXIT_BOUND_S
            assert proc.wait(timeout=10) == 0
        else:
            with pytest.raises(subprocess.TimeoutExpired):
                proc.wait(timeout=3)
    finally:
        stop_process(proc, grace=1)


def test_a_ctrl_c_inside_an_imports_weakref_callback_still_ends_a_starting_process(tmp_path):
    """CPython prints and ignores an exception raised in a weakref callback (importlib's module
    locks run one), so a Ctrl-C landing there during start-up was lost: a `fmrc run` lived on
    after it (fresh-clone CI).  Under fmrc's start-up guard (the kernel's default action) that signal ends the process at once."""
    script = (
        "import os, signal, sys, time, weakref\n"
        "if sys.argv[1] == 'guarded':\n"
        "    from fmrc.launch import guard_startup\n"
        "    guard_startup()\n"
        "class A: pass\n"
        "a = A()\n"
        "def callback(_):\n"
        "    os.kill(os.getpid(), signal.SIGINT)\n"
        "    time.sleep(0.2)  # the Python handler runs here, inside the callback\n"
        "ref = weakref.ref(a, callback)\n"
        "del a\n"
        "print('survived', flush=True)\n"
    )
    unguarded = subprocess.run([sys.executable, "-c", script, "plain"], capture_output=True, text=True, timeout=30)
    assert "survived" in unguarded.stdout and "KeyboardInterrupt" in unguarded.stderr  # the loss itself
    guarded = subprocess.run([sys.executable, "-c", script, "guarded"], capture_output=True, text=True, timeout=30)
    assert "survived" not in guarded.stdout and guarded.returncode == -signal.SIGINT, guarded
