"""Starting a set of nodes as processes, and ending every one of them by its PID.

Each child gets its own process group, so a Ctrl-C in the terminal reaches the
launcher only; the launcher then asks each child to stop (SIGINT, then SIGTERM,
then SIGKILL), newest first, so that the router goes last.
"""

from __future__ import annotations

import os
import select
import signal
import subprocess
import sys
import threading
import time
from dataclasses import dataclass


class StopFlag:
    """A stop request (SIGINT/SIGTERM, or ``set()`` from any thread) that is safe to raise
    from a signal handler.

    The handler only sets a plain attribute and writes one byte to a non-blocking pipe; it
    never takes a lock.  ``threading.Event.set()`` in a handler can deadlock: the handler runs
    on the main thread, which may be holding that Event's lock inside ``wait()`` when the
    signal lands.  ``wait()`` blocks in ``select`` on the pipe (no lock either), so it returns
    as soon as the request arrives, in any thread.  The flag stays raised once raised.
    """

    def __init__(self) -> None:
        self.signum: int | None = None
        self._raised = False
        self._r, self._w = os.pipe()
        os.set_blocking(self._r, False)
        os.set_blocking(self._w, False)

    def install(self, signals: tuple[int, ...] = (signal.SIGINT, signal.SIGTERM),
                exit_within: float | None = None) -> StopFlag:
        """Make ``signals`` raise this flag (call from the main thread); it ends the start-up
        guard (``guard_startup``).

        With ``exit_within`` the process ends by itself at most that many seconds after the first
        signal, even if its main thread is stuck in a call that never returns (a node must never
        outlive a killed launcher): Python runs a signal's handler only between bytecodes of the
        main thread, but its C-level handler writes to the wake-up fd at once, and a watchdog
        thread waiting on that fd ends the process when the bound has passed."""
        end_startup_guard()
        for sig in signals:
            signal.signal(sig, self._on_signal)
        if exit_within is not None:
            r, w = os.pipe()
            os.set_blocking(w, False)
            signal.set_wakeup_fd(w, warn_on_full_buffer=False)
            threading.Thread(target=_exit_after_signal, args=(r, exit_within), daemon=True,
                             name="stop-watchdog").start()
        return self

    def _on_signal(self, signum: int, _frame: object) -> None:
        self.signum = signum
        self.set()

    def set(self) -> None:
        self._raised = True
        try:
            os.write(self._w, b"!")
        except OSError:  # the pipe is full: a wake-up is pending already
            pass

    def is_set(self) -> bool:
        return self._raised

    def wait(self, timeout: float | None = None) -> bool:
        """True as soon as the flag is raised, False after ``timeout`` seconds without.

        The wait is cut into slices of at most ``_WAIT_SLICE_S``: a signal the kernel delivers to
        another thread (one of Zenoh's) does not interrupt the main thread's ``select``, and its
        Python handler, the one that raises the flag, runs only when the main thread is back in
        the interpreter (a router signalled so once slept on until its watchdog ended it)."""
        deadline = None if timeout is None else time.monotonic() + timeout
        while not self._raised:
            left = _WAIT_SLICE_S if deadline is None else min(_WAIT_SLICE_S, deadline - time.monotonic())
            if left <= 0:
                break
            select.select([self._r], [], [], left)  # the byte is never read: every waiter wakes
        return self._raised


# how long a StopFlag.wait may leave a signal's Python handler waiting (see StopFlag.wait)
_WAIT_SLICE_S = 0.1


# a node asked to stop by a signal (Ctrl-C, `stop_process`, its launcher's death) is gone within this
NODE_EXIT_BOUND_S = 10.0
_guarded = False  # guard_startup's: on until the command takes signals over


def guard_startup() -> None:
    """From the first line of `fmrc` until its command takes signals over (``StopFlag.install``,
    ``end_startup_guard``), SIGINT and SIGTERM have the kernel's default action: they end the
    process at once, whatever it is doing; it has nothing to save yet.

    Why not Python's KeyboardInterrupt: CPython prints and *ignores* an exception raised in a
    weakref callback or in a class's ``__set_name__``, and imports run both (importlib's module
    locks), so a Ctrl-C during start-up could be lost and the process live on; and a Python
    handler runs only between bytecodes, never while the main thread is in a long C call (a Zenoh
    session opening).  Call from the main thread of a process of our own, never on a library's
    import (it replaces the handlers)."""
    global _guarded
    signal.signal(signal.SIGINT, signal.SIG_DFL)
    signal.signal(signal.SIGTERM, signal.SIG_DFL)
    _guarded = True


def end_startup_guard() -> None:
    """The command handles signals from now on: SIGINT raises KeyboardInterrupt again (a command
    that cleans up catches it), as in any Python program.  No-op when no guard is on."""
    global _guarded
    if _guarded:
        _guarded = False
        signal.signal(signal.SIGINT, signal.default_int_handler)


def _exit_after_signal(wakeup_r: int, within: float) -> None:
    signum = os.read(wakeup_r, 1)  # blocks until a signal's C-level handler writes its number
    time.sleep(within)
    os.write(2, f"fmrc: still running {within:g} s after signal {signum[0] if signum else '?'}: exiting\n".encode())
    os._exit(128 + (signum[0] if signum else 0))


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
        launcher = os.getpid()
        proc = subprocess.Popen(
            argv, env=self.env, stdin=subprocess.DEVNULL, stdout=stderr or subprocess.DEVNULL,
            stderr=stderr, start_new_session=True, preexec_fn=lambda: _die_with_parent(launcher),
        )
        child = Child(name, proc)
        self.children.append(child)
        return child

    def python(self, name: str, module: str, args: list[str], executable: str | None = None) -> Child:
        return self.start(name, [executable or sys.executable, "-m", module, *args])

    def stop_all(self, grace: float = 5.0) -> None:
        for child in reversed(self.children):
            stop_process(child.proc, grace)


def _die_with_parent(launcher: int) -> None:
    """In the child, before exec: SIGTERM when the launcher dies, even by SIGKILL (Linux only),
    so that no node outlives a killed `fmrc run`."""
    try:
        import ctypes

        libc = ctypes.CDLL(None, use_errno=True)
        libc.prctl(1, signal.SIGTERM)  # PR_SET_PDEATHSIG
    except (OSError, AttributeError):
        pass
    if os.getppid() != launcher:  # the launcher died before prctl: nobody will send the signal
        os._exit(1)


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


class Session:
    """What `fmrc run <domain>` does for every domain: a router (unless joining one), nodes as
    processes with their logs beside the results file, a progress bar fed by the runner's trial
    summaries, Ctrl-C, and every child stopped by its PID at the end.

    Use: ``with Session(bus_config, results, summary_key, total) as s: s.node(...); ...;
    code = s.play(runner, controller)``.
    """

    def __init__(self, bus_config, results: str, summary_key: str, total: int | None, *,
                 teams: tuple[str, ...] = (), secure_dir: str | None = None):
        """``teams``: one namespace per team (the session's total counts every team's trials);
        ``secure_dir``: a `fmrc secure init` directory, whose router.json5 the session's router
        serves with and whose organiser.json5 every fmrc node uses."""
        from pathlib import Path

        from rich.console import Console

        from .bus import DEFAULT_ENDPOINT
        from .results import ResultsError

        if Path(results).exists():
            raise ResultsError(f"results file {results} exists; choose another --results or remove it")
        self.stopping = StopFlag().install()
        self.console = Console(stderr=True)
        self.results = results
        self.log_dir = str(Path(results).with_suffix("")) + ".logs"
        self.launcher = Launcher(log_dir=self.log_dir)
        self.teams = tuple(teams)
        self.secure_dir = secure_dir
        router_config = None
        if secure_dir is not None:
            from .bus import BusConfig
            from .bus.config import config_endpoints

            organiser, router_config = str(Path(secure_dir) / "organiser.json5"), str(Path(secure_dir) / "router.json5")
            for path in (organiser, router_config):
                if not Path(path).is_file():
                    raise ResultsError(f"{path} does not exist: make {secure_dir} with `fmrc secure init`")
            bus_config = BusConfig(listen=bus_config.listen, connect=bus_config.connect, mode=bus_config.mode,
                                   config_file=organiser, namespace=bus_config.namespace)
        self.bus_config = bus_config
        self.router: Child | None = None
        config = ["--zenoh-config", bus_config.config_file] if bus_config.config_file else []
        if bus_config.connect:  # an external router or peer: join it
            self.hub = bus_config.connect[0]
            endpoints = [a for ep in bus_config.connect for a in ("--connect", ep)]
        else:
            if router_config is not None:  # where the teams connect: the organiser's endpoint
                self.hub = config_endpoints(bus_config.config_file, "connect")[0]
                router_argv = ["router", "--zenoh-config", router_config]
            else:
                self.hub = (bus_config.listen or [DEFAULT_ENDPOINT])[0]
                router_argv = ["router", "--listen", self.hub, *config]
            self._refuse_if_served()
            self.router = self.launcher.python("router", "fmrc", router_argv)
            try:
                self._wait_for_own_router()
            except BaseException:
                self.launcher.stop_all()
                raise
            endpoints = ["--connect", self.hub]
        self.bus_argv = endpoints + config
        from .bus.config import tcp_host_port

        hub = tcp_host_port(self.hub)
        self.peers = hub is not None and hub[0] in ("127.0.0.1", "localhost") and not bus_config.config_file
        if self.peers:
            # on one machine every node is a peer with a loopback listener of its own: the router
            # introduces them (gossip) and they then talk directly, which halves a round trip
            self.bus_argv += ["--listen", "tcp/127.0.0.1:0"]
        self._summary_key, self._total = summary_key, total
        self.watcher = self.peer_view = None
        self._closing = StopFlag()

    def namespaces(self) -> list[str]:
        """One namespace per team, or the session's own."""
        return list(self.teams) or [self.bus_config.namespace]

    def _refuse_if_served(self) -> None:
        """Never join a foreign session: an endpoint that is already served is an error that
        names what holds it (the liveliness tokens, as `fmrc nodes --connect EP` lists them)."""
        from .bus import BusError
        from .bus.session import nodes_at

        held = nodes_at(self.hub, self.bus_config.config_file)
        if held is not None:
            who = ", ".join(held) if held else "something that shows no fmrc node (not an fmrc bus, or one " \
                                                "this configuration cannot join)"
            raise BusError(f"{self.hub} is already served, by {who}; stop that session, join it with "
                           f"--connect {self.hub}, or choose another --listen endpoint")

    def _wait_for_own_router(self, timeout: float = 15.0) -> None:
        """Until this session's router (and not another that won the port meanwhile) serves."""
        from .bus import BusError
        from .bus.names import ROUTER_NODE
        from .bus.session import nodes_at

        own = f"{ROUTER_NODE}/{self.router.pid}@"
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline and not self.stopping.is_set():
            if self.router.proc.poll() is not None:
                held = nodes_at(self.hub, self.bus_config.config_file)
                why = f"; {self.hub} is served by {', '.join(held)}" if held else ""
                raise BusError(f"the router could not start on {self.hub} (code {self.router.proc.returncode})"
                               f"{why}; see {self.log_dir}/router.log")
            held = nodes_at(self.hub, self.bus_config.config_file, timeout=0.5)
            if held and any(n.startswith(own) for n in held):
                return
            if held and any(n.startswith(ROUTER_NODE + "/") for n in held):
                raise BusError(f"{self.hub} is already served, by {', '.join(held)}; not joining that session")
            time.sleep(0.05)
        if self.stopping.is_set():
            raise KeyboardInterrupt
        raise BusError(f"the router did not come up on {self.hub}; see {self.log_dir}/router.log")

    def __enter__(self) -> Session:
        from .bus import Bus, BusConfig

        c = self.bus_config
        self.watcher = Bus(BusConfig(connect=[self.hub], namespace="" if self.teams else c.namespace,
                                     config_file=c.config_file), "fmrc_run")
        if self.peers:
            # the nodes' own view of the bus, to tell who is on the router but out of their reach
            self.peer_view = Bus(BusConfig(connect=[self.hub], listen=["tcp/127.0.0.1:0"], namespace=c.namespace),
                                 "fmrc_run_peer_view")
            import threading

            threading.Thread(target=self._warn_unreachable, daemon=True).start()
        return self

    def __exit__(self, *exc: object) -> None:
        self._closing.set()  # ends the reachability check
        for bus in (self.peer_view, self.watcher):
            if bus is not None:
                bus.close()
        self.launcher.stop_all()

    def _warn_unreachable(self, every_s: float = 2.0) -> None:
        """Say which node is on the router but unheard by the session's peers: a Zenoh peer
        that does not gossip (a router does not forward between peers), which would otherwise
        wait for answers that never come with nobody saying why."""
        suspects: set[str] = set()
        warned: set[str] = set()
        own = (self.watcher.sender_id, self.peer_view.sender_id)
        while not self._closing.wait(every_s):
            try:
                unheard = set(self.watcher.alive_nodes(0.5)) - set(self.peer_view.alive_nodes(0.5)) - set(own)
            except Exception:  # the session is closing
                return
            for node in sorted((unheard & suspects) - warned):  # twice in a row: not a node just arriving
                self.console.print(f"[yellow]{node} is on the router but out of the session's reach: it is "
                                   "a Zenoh peer that does not gossip, and a router does not forward between "
                                   "peers; it must connect as a client or keep gossip on (docs/protocol.md, "
                                   "Connecting)")
                warned.add(node)
            suspects = unheard

    def _namespace_argv(self, namespace: str | None) -> list[str]:
        namespace = self.bus_config.namespace if namespace is None else namespace
        return ["--namespace", namespace] if namespace else []

    def node(self, name: str, argv: list[str], namespace: str | None = None, ros2: bool = False) -> Child:
        """``fmrc node ARGV...`` on this session's bus (in ``namespace``, default the session's).
        ``ros2``: a runner that hosts the ROS 2 bridge (``--ros2``), run by the ROS 2 environment's Python."""
        if not ros2:
            return self.launcher.python(name, "fmrc", ["node", *argv, *self.bus_argv, *self._namespace_argv(namespace)])
        import os

        python = ros2_python()
        self.console.print(f"waiting for a ROS 2 controller on ROS_DOMAIN_ID={os.environ.get('ROS_DOMAIN_ID', '0')} "
                           f"(the bridge hosted by the {name} runner, {python}; namespace "
                           f"'{namespace or self.bus_config.namespace}')")
        return self.launcher.python(name, "fmrc", ["node", *argv, "--ros2", *self.bus_argv,
                                                   *self._namespace_argv(namespace)], executable=python)

    def controller(self, module: str | None, namespace: str | None = None, name: str = "controller") -> Child | None:
        """A bundled controller; with a secure set-up, a team's plays with the team's own configuration
        (its access rights), as it would from its own machine."""
        ns = self.bus_config.namespace if namespace is None else namespace
        if module is None:
            self.console.print(f"waiting for an external controller on {self.hub} (namespace '{ns}')")
            return None
        argv = self.bus_argv + self._namespace_argv(namespace)
        if self.secure_dir is not None and ns in self.teams:
            from pathlib import Path

            argv = ["--connect", self.hub, "--zenoh-config", str(Path(self.secure_dir) / f"{ns}.json5"),
                    *self._namespace_argv(namespace)]
        return self.launcher.python(name, module, argv)

    def ros2_bridge(self, domain: str, namespace: str | None = None) -> Child:
        """`--controller ros2`: the ROS 2 bridge as the session's controller; a ROS 2 node plays."""
        import os

        python = ros2_python()
        self.console.print(f"waiting for a ROS 2 controller on ROS_DOMAIN_ID={os.environ.get('ROS_DOMAIN_ID', '0')} "
                           f"(the bridge: {python} -m fmrc bridge ros2; namespace '{namespace or self.bus_config.namespace}')")
        return self.launcher.start("ros2_bridge", [python, "-m", "fmrc", "bridge", "ros2", "--domain", domain,
                                                   *self.bus_argv, *self._namespace_argv(namespace)])

    def play(self, runner: Child | list[Child], controller: Child | None | list[Child | None]) -> int:
        """Show progress until every runner has finished; 0, 1 (a child failed) or 130 (Ctrl-C).
        With teams, a team's controller that exits ends only its own trials: its runner records
        them (no START, a lost controller) and the other teams play on."""
        from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn

        from .msgs import TrialSummary

        runners = runner if isinstance(runner, list) else [runner]
        controllers = [c for c in (controller if isinstance(controller, list) else [controller]) if c is not None]
        progress = Progress(TextColumn("[bold]trials"), BarColumn(), MofNCompleteColumn(), TimeElapsedColumn(),
                            TextColumn("{task.description}"), console=self.console, transient=False)
        task = progress.add_task("", total=self._total)
        done: dict[str, int] = {}

        def on_summary(team: str, s: TrialSummary) -> None:
            done[team] = s.trial + 1
            progress.update(task, completed=sum(done.values()), description=f"last: {team} {s.end_reason}".strip())

        for team in self.teams or ("",):
            key = f"{team}/{self._summary_key}" if self.teams else self._summary_key
            self.watcher.subscribe(key, TrialSummary, lambda s, team=team: on_summary(team, s))
        code = 0
        running, reported = list(runners), set()
        with progress:
            while not self.stopping.is_set() and running:
                watched = running + [c for c in controllers if c.pid not in reported]
                watched += [self.router] if self.router else []
                ended = wait_any(watched, timeout=0.2)
                if ended is None:
                    continue
                if ended in running:
                    running.remove(ended)
                    continue
                if ended is self.router:
                    self.console.print(f"[red]the router exited mid-session (code {ended.proc.returncode}); "
                                       f"every node is stopped; see {self.log_dir}/router.log")
                    code = 1
                    break
                reported.add(ended.pid)
                if self.teams and ended.proc.returncode == 0:
                    continue  # a team's controller that is done playing (its runner may be finishing)
                self._report_failure(ended.name, f"exited (code {ended.proc.returncode})")
                code = 1
                if not self.teams:
                    break
        self.launcher.stop_all()
        for r in runners:
            if r.proc.returncode not in (0, None) and code == 0 and not self.stopping.is_set():
                self._report_failure(r.name, f"failed (code {r.proc.returncode})")
                code = 1
        return 130 if self.stopping.is_set() else code

    def _report_failure(self, name: str, what: str, lines: int = 15) -> None:
        """Say which child failed and show the end of its log: the traceback a user would look
        for first (the whole log stays in the logs directory)."""
        from pathlib import Path

        path = Path(self.log_dir) / f"{name}.log"
        self.console.print(f"[red]the {name} {what}; see {path}")
        try:
            tail = path.read_text(errors="replace").splitlines()[-lines:]
        except OSError:
            return
        if tail:
            self.console.print(f"last lines of {path.name}:\n" + "\n".join("  " + line for line in tail),
                               markup=False, highlight=False, style="dim")

    def print_table(self, table, results: str | None = None) -> None:
        """The final table goes to stdout, wide enough even when stdout is not a terminal."""
        import sys

        from rich.console import Console

        Console(width=None if sys.stdout.isatty() else 160).print(table)
        print(f"results: {results or self.results}\nlogs:    {self.log_dir}/")


def add_team_args(run) -> None:
    """`fmrc run <domain>`'s options of a competition: --teams and --secure."""
    run.add_argument("--teams", metavar="T1,T2", help="play every trial for each of these teams in parallel, one "
                                                      "namespace and one results file (RESULTS.<team>.json) each")
    run.add_argument("--secure", metavar="DIR", help="a `fmrc secure init` directory: the router serves with its "
                                                     "router.json5, fmrc's nodes use organiser.json5, bundled "
                                                     "controllers their team's file")


def parse_teams(text: str | None) -> tuple[str, ...]:
    """``team1,team2`` -> the teams (each a namespace, a user name, a certificate's common name)."""
    from .config import ConfigError
    from .secure.acl import check_team_name

    if not text:
        return ()
    teams = tuple(t.strip() for t in text.split(",") if t.strip())
    try:
        for team in teams:
            check_team_name(team)
    except ValueError as exc:
        raise ConfigError(f"--teams: {exc}") from None
    if len(set(teams)) != len(teams) or not teams:
        raise ConfigError(f"--teams {text!r}: expected distinct comma-separated team names")
    return teams


def results_per_team(results: str, teams: tuple[str, ...]) -> dict[str, str]:
    """``out.json`` -> ``{team: out.<team>.json}`` (``{"": out.json}`` without teams), none existing yet."""
    from pathlib import Path

    from .results import ResultsError

    path = Path(results)
    files = {team: str(path.with_name(f"{path.stem}.{team}{path.suffix or '.json'}")) for team in teams}
    files = files or {"": results}
    for name in files.values():
        if Path(name).exists():
            raise ResultsError(f"results file {name} exists; choose another --results or remove it")
    return files


def print_leaderboard(domain: str, files: dict[str, str], controller: str) -> None:
    """The domain's own scorer (its `Scorer` hook) over every team's results file."""
    from pathlib import Path

    from .domains import registry

    scorer = registry.find(domain).scorer
    present = [f"{team}/{controller}={path}" for team, path in files.items() if Path(path).exists()]
    if scorer is not None and present:
        print(scorer.render(scorer.score_files(present, None), trials=False))


def ros2_python() -> str:
    """The Python of the ROS 2 environment: $FMRC_ROS2_PYTHON, this one when it has rclpy, else
    .venv-ros2 (of the current directory, then of the source tree) made by `make ros2`."""
    import importlib.util
    import os
    import sys
    from pathlib import Path

    from .bus import BusError

    if os.environ.get("FMRC_ROS2_PYTHON"):
        return os.environ["FMRC_ROS2_PYTHON"]
    if importlib.util.find_spec("rclpy") is not None:
        return sys.executable
    for root in (Path.cwd(), Path(__file__).resolve().parents[1]):
        python = root / ".venv-ros2" / "bin" / "python"
        if python.exists():
            return str(python)
    raise BusError("--controller ros2 needs the ROS 2 environment: run `make ros2` (or set FMRC_ROS2_PYTHON)")


def run_bundled_controller(module: str, bus_config) -> int:
    """`fmrc node <domain>-controller NAME`: a bundled controller in this process, on this bus."""
    import runpy
    import sys

    argv = [a for ep in bus_config.connect for a in ("--connect", ep)]
    argv += ["--namespace", bus_config.namespace] if bus_config.namespace else []
    if bus_config.config_file:
        argv += ["--zenoh-config", bus_config.config_file]
    sys.argv = [module, *argv]
    runpy.run_module(module, run_name="__main__")
    return 0


def serve_runner_node(bus, node, log, what: str, ros2_domain: str | None = None) -> None:
    """Run a trial runner's node until it has finished or a signal arrives, then close its bus.
    ``ros2_domain``: host the ROS 2 bridge of that domain on the runner's session (``--ros2``)."""
    import gc

    hosted = None
    try:
        # the node's main loop reads stop_event.is_set() at least every step period
        # or 0.1 s; a StopFlag gives it that without a lock in the signal handler
        node.stop_event = StopFlag().install(exit_within=NODE_EXIT_BOUND_S)
        if ros2_domain is not None:
            hosted = host_ros2_bridge(bus, ros2_domain)
        # what exists now lives for the whole run: keep the collector's full passes from walking it
        gc.collect()
        gc.freeze()
        node.run()
        time.sleep(0.2)  # let the last messages reach subscribers before the session goes
    finally:
        if hosted is not None:
            hosted.close()
        bus.close()
    log.info("%s done: %d trials recorded in %s", what, node.writer.count, node.writer.path)


def hosted_ros2_bridge_class():
    """The hosted bridge's class (``fmrc.bridge_ros.hosted.HostedBridge``), or a clear error when this
    Python has no rclpy: a runner checks it before it opens its session or its results file."""
    from .bus import BusError

    try:
        from .bridge_ros.hosted import HostedBridge
    except ImportError as exc:
        raise BusError(f"--ros2 hosts the ROS 2 bridge in the runner, which then runs in the ROS 2 environment "
                       f"(`make ros2`, then .venv-ros2/bin/fmrc node ... --ros2): {exc}") from None
    return HostedBridge


def host_ros2_bridge(bus, domain: str):
    """The ROS 2 bridge of ``domain`` on ``bus`` (the runner's session), spinning on its own thread."""
    return hosted_ros2_bridge_class()(bus, domain)


def controller_main(node: str, play, *, description: str, argv: list[str] | None = None, add_args=None) -> int:
    """The command line every bundled controller shares: bus options, logging, Ctrl-C.

    ``play(bus, args)`` plays trials and returns how many; ``add_args(parser)`` adds a
    controller's own options."""
    import argparse
    import logging
    import sys

    from .bus import Bus, BusConfig, BusError

    p = argparse.ArgumentParser(description=description)
    p.add_argument("--connect", action="append", default=[], metavar="EP")
    p.add_argument("--listen", action="append", default=[], metavar="EP")
    p.add_argument("--zenoh-config", metavar="FILE")
    p.add_argument("--namespace", default="")
    p.add_argument("--trials", type=int, help="stop after this many trials")
    if add_args is not None:
        add_args(p)
    args = p.parse_args(argv)
    logging.basicConfig(level=logging.INFO, stream=sys.stderr, format="%(asctime)s %(name)s: %(message)s")
    try:
        bus = Bus(BusConfig(listen=args.listen, connect=args.connect, config_file=args.zenoh_config,
                            namespace=args.namespace), node)
    except BusError as exc:
        print(f"{node}: {exc}", file=sys.stderr)
        return 2
    end_startup_guard()  # from here a Ctrl-C closes the bus (KeyboardInterrupt below)
    try:
        played = play(bus, args)
        logging.getLogger(f"fmrc.{node}").info("played %d trials", played)
    except KeyboardInterrupt:
        pass
    finally:
        bus.close()
    return 0
