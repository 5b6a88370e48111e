"""Command-line entry points of Dubins traffic: every node, a whole session, plotting and scoring.

`fmrc run dubins-traffic` starts a router, the maestro, the monitor (in the maestro's process,
``--monitor maestro``, the default, or its own), the pose
tracker (in the maestro's process, ``--tracker maestro``, the default, or its own), the e-agents
(in the maestro's process, ``--eagents maestro``, the default; all in one process of their own,
``--eagents hosted``; or one process per e-agent, ``--eagents separate``) and the controller,
shows a progress bar, and prints the per-trial score table.
`fmrc node dubins-maestro|dubins-monitor|dubins-tracker|dubins-eagents|dubins-eagent NAME|
dubins-controller NAME` runs one of them (for multi-machine set-ups).
"""

from __future__ import annotations

import argparse
import json
import logging
import secrets
import threading
import time
from datetime import datetime
from pathlib import Path
from typing import TYPE_CHECKING, Any

from ... import __version__
from ...bus import BusConfig
from ...config import ConfigError
from ...launch import (
    NODE_EXIT_BOUND_S,
    Session,
    StopFlag,
    add_team_args,
    parse_teams,
    print_leaderboard,
    results_per_team,
    run_bundled_controller,
    serve_runner_node,
)
from ...msgs import ProblemInstanceJSON
from ...results import ResultsWriter, load
from . import compiled, policy_kernels
from .instance import EGO, PROBLEM_DOMAIN, TrialsConfig, load_instances, load_trialconf
from .protocol import INSTANCE, SUMMARY

if TYPE_CHECKING:  # the session (and zenoh) is imported by the commands that join the bus, not by `fmrc score`
    from ...bus import Bus
    from .tracker import TrackerConfig

log = logging.getLogger("fmrc.dubins_traffic")

EAGENT_HOSTING = ("maestro", "hosted", "separate")
TRACKER_HOSTING = ("maestro", "separate")
MONITOR_HOSTING = ("separate", "maestro")
EAGENTS_NODE = "dubins_eagents"  # the node hosting every e-agent
CONTROLLERS = {"reference": "fmrc.controllers.dubins_traffic.reference",
               "idle": "fmrc.controllers.dubins_traffic.idle"}  # idle: answers (0, 0) at once
DEFAULT_CONTROLLER = "reference"

DEFAULT_TRIALCONF: dict[str, Any] = {
    "version": 0, "problem_domain": "dubins_traffic",
    "rnd": {"version": 0, "length": 3, "transform": [0, 0, 0], "shape": [3, 4]},
    "e-agents": [{"type": "fmrc/wander", "name": "agent0"}, {"type": "fmrc/blocker", "name": "agent1"}],
    "duration_bounds": [30, 60], "number_goals_bounds": [1, 3],
}


def trialconf_from(args: argparse.Namespace) -> TrialsConfig:
    """The trials configuration of the options; with ``--instances`` (and neither ``--trials`` nor
    a configured ``number_trials``) there is one trial per listed instance."""
    from dataclasses import replace

    conf = load_trialconf(args.trialconf) if args.trialconf else TrialsConfig.from_dict(DEFAULT_TRIALCONF)
    if args.trials is not None:
        if args.trials < 0:
            raise ConfigError("--trials must be >= 0")
        conf = replace(conf, number_trials=args.trials)
    elif conf.number_trials is None and getattr(args, "instances", None):
        conf = replace(conf, number_trials=len(load_instances(args.instances)))
    return conf


def e_agent_names(conf: TrialsConfig, args: argparse.Namespace) -> list[str]:
    """Every e-agent that may drive in the session: the configuration's and the listed instances'."""
    names = [a.name for a in conf.e_agents]
    for listed in load_instances(args.instances) if getattr(args, "instances", None) else []:
        names += [a.name for a in listed.instance.e_agents if a.name not in names]
    return names


def add_trial_args(p: argparse.ArgumentParser, monitor: str = "separate") -> None:
    """The options of trials; ``monitor``: the default of ``--monitor`` (`fmrc run`'s is the maestro;
    a maestro node started by hand keeps the monitor node beside it)."""
    p.add_argument("--trialconf", help="trials configuration (JSON; the reference's keys plus fmrc's)")
    p.add_argument("--trials", type=int, help="number of trials (overrides number_trials)")
    p.add_argument("--seed", type=int, help="seed of every draw (default: random, recorded)")
    p.add_argument("--instances", help="play these trials in order, the same for every team: a JSON list of "
                                       "problem instances or a results file (its instances, spawn poses, durations)")
    p.add_argument("--clock", choices=["realtime", "lockstep"], default="realtime")
    p.add_argument("--period", type=float, default=0.05, help="simulation step in seconds (default 0.05: 20 Hz)")
    p.add_argument("--step-budget", type=float, default=0.2,
                   help="lockstep: wall seconds to wait for every car's command after each state")
    p.add_argument("--command-timeout", type=float, default=0.5,
                   help="simulated seconds after which a car's last command decays to zero")
    p.add_argument("--lost-after", type=float, default=10.0,
                   help="lockstep: wall seconds of consecutive expired step budgets without a command for "
                        "ego after which the trial ends as controller_lost (0: never)")
    p.add_argument("--start-timeout", type=float, default=600.0,
                   help="seconds a trial on offer waits for START before the session ends (0: for ever)")
    p.add_argument("--results", help="results file (default results/dubins_traffic-<date>.json)")
    p.add_argument("--eagents", choices=EAGENT_HOSTING, default="maestro",
                   help="maestro: every e-agent played by the maestro itself (the fastest); hosted: every "
                        "e-agent in one node of its own (dubins-eagents); separate: a node per e-agent (the "
                        "maestro lets only that node drive its car)")
    p.add_argument("--tracker", choices=TRACKER_HOSTING, default="maestro",
                   help="maestro: the pose tracker runs in the maestro's process; separate: its own node "
                        "(dubins-tracker)")
    p.add_argument("--monitor", choices=MONITOR_HOSTING, default=monitor,
                   help="maestro: the maestro's process runs the monitor on the states it publishes (the same "
                        "labels, infractions and report, under the monitor's name: no process, no reception of "
                        "every state); separate: the node dubins-monitor (default: " + monitor + ")")


def add_tracker_args(p: argparse.ArgumentParser) -> None:
    g = p.add_argument_group("pose tracker")
    g.add_argument("--tracker-rate", type=float, default=20.0, help="measurements per simulated second")
    g.add_argument("--tracker-noise-xy", type=float, default=0.0, help="position noise (m, std dev)")
    g.add_argument("--tracker-noise-theta", type=float, default=0.0, help="heading noise (rad, std dev)")
    g.add_argument("--tracker-latency", type=float, default=0.0, help="simulated seconds before a measurement arrives")
    g.add_argument("--tracker-dropout", type=float, default=0.0, help="probability that a measurement is lost")


def tracker_config(args: argparse.Namespace) -> TrackerConfig:
    from .tracker import TrackerConfig

    try:
        return TrackerConfig(args.tracker_rate, args.tracker_noise_xy, args.tracker_noise_theta,
                             args.tracker_latency, args.tracker_dropout)
    except ValueError as exc:
        raise ConfigError(f"--tracker-*: {exc}") from None


def default_results_path() -> str:
    return f"results/dubins_traffic-{datetime.now().strftime('%Y%m%d-%H%M%S')}.json"


def _serve(bus: Bus, stop: StopFlag) -> None:
    stop.install(exit_within=NODE_EXIT_BOUND_S)  # a signal handler that takes no lock (see StopFlag)
    try:
        stop.wait()
    finally:
        bus.close()


def _catch_up(bus: Bus, on_instance) -> None:
    """Nodes started after the maestro read its latched instance (handlers ignore repeats)."""
    latched = bus.get_latched(INSTANCE, ProblemInstanceJSON, timeout=1.0)
    if latched is not None:
        on_instance(latched)


def _once_per_stamp(handler):
    seen: set[tuple[int, int, bool]] = set()
    lock = threading.Lock()

    def wrapped(msg: ProblemInstanceJSON) -> None:
        key = (msg.stamp.sec, msg.stamp.nanosec, bool(msg.problemjson))
        with lock:
            if key in seen:
                return
            seen.add(key)
        handler(msg)

    return wrapped


def serve_maestro(args: argparse.Namespace, bus_config: BusConfig) -> int:
    """`fmrc node dubins-maestro`: serve trials until the last is recorded or a signal arrives."""
    from ...bus import Bus
    from .node import MaestroNode
    from .runner import IN_PROCESS, MaestroCore

    conf = trialconf_from(args)
    seed = args.seed if args.seed is not None else secrets.randbits(32)
    for opt in ("lost_after", "start_timeout", "monitor_wait"):
        if not getattr(args, opt) >= 0:
            raise ConfigError(f"--{opt.replace('_', '-')} must be >= 0, got {getattr(args, opt)}")
    header = {"problem_domain": PROBLEM_DOMAIN, "trialconf": conf.to_dict(), "seed": seed, "clock": args.clock,
              "eagents": args.eagents, "tracker": args.tracker, "monitor": args.monitor,
              "period": args.period, "command_timeout": args.command_timeout, "start_timeout": args.start_timeout,
              "generator": "fmrc " + __version__}
    if args.clock == "lockstep":
        header.update(step_budget=args.step_budget, lost_after=args.lost_after)
    listed = load_instances(args.instances) if args.instances else None
    if listed is not None:
        header["instances"] = str(args.instances)
    names = e_agent_names(conf, args)
    cars = [EGO] + names
    if args.eagents == "maestro" and names:
        policy_kernels.warm_up()  # now, not at the first state of a lockstep trial
    compiled.warm_up("unicycle_step", *(("locate",) if args.monitor == "maestro" else ()))
    bus = Bus(bus_config, "dubins_traffic_maestro")
    try:
        # an e-agent car is driven only by the node of that e-agent (see serve_eagent), or the maestro
        owners = {name: IN_PROCESS if args.eagents == "maestro" else bus.key(eagent_node(name, args.eagents)) + "/"
                  for name in names}
        core = MaestroCore(conf, seed, conf.number_trials, args.clock, args.period, args.command_timeout, owners,
                           instances=listed)
        writer = ResultsWriter(args.results or default_results_path(), header)
        node = MaestroNode(bus, core, writer, cars, args.step_budget, monitor_wait=args.monitor_wait,
                           lost_after=args.lost_after, start_timeout=args.start_timeout,
                           eagents_here=args.eagents == "maestro",
                           tracker=tracker_config(args) if args.tracker == "maestro" else None,
                           monitor_here=args.monitor == "maestro")
    except Exception:
        bus.close()
        raise
    log.info("maestro ready: seed %d, %s clock, results in %s", seed, args.clock, writer.path)
    serve_runner_node(bus, node, log, "maestro")
    return node.exit_code


def serve_monitor(args: argparse.Namespace, bus_config: BusConfig) -> int:
    from ...bus import Bus
    from .monitor_node import MonitorNode

    compiled.warm_up("locate")  # now, not at the first state of a lockstep trial
    bus = Bus(bus_config, "dubins_traffic_monitor")
    node = MonitorNode(bus)
    _catch_up(bus, node._on_instance)
    log.info("monitor ready")
    stop = StopFlag()
    threading.Thread(target=lambda: [node.tick() for _ in iter(lambda: stop.wait(0.2), True)], daemon=True).start()
    _serve(bus, stop)
    return 0


def serve_tracker(args: argparse.Namespace, bus_config: BusConfig) -> int:
    from ...bus import Bus
    from .tracker_node import TrackerNode

    config = tracker_config(args)
    bus = Bus(bus_config, "dubins_traffic_tracker")
    node = TrackerNode(bus, config)
    _catch_up(bus, node._on_instance)
    log.info("tracker ready: %s", config)
    _serve(bus, StopFlag())
    return 0


def eagent_node(name: str | None, hosting: str = "separate") -> str:
    """The node name driving e-agent `name` (None: the hosting node): the maestro lets only that
    node drive its car."""
    return EAGENTS_NODE if hosting == "hosted" or name is None else f"dubins_eagent_{name}"


def serve_eagent(args: argparse.Namespace, bus_config: BusConfig) -> int:
    """`fmrc node dubins-eagent NAME` (one e-agent) or `fmrc node dubins-eagents` (all of them)."""
    from ...bus import Bus
    from .eagents_node import EAgentNode

    name = getattr(args, "name", None)
    if name is None:  # every e-agent here: compiled (see EAgentNode), loaded now, not at a trial's first state
        policy_kernels.warm_up()
    bus = Bus(bus_config, eagent_node(name))
    node = EAgentNode(bus, name)
    _catch_up(bus, node._on_instance)
    log.info("e-agent %s ready", name or "host (every e-agent)")
    _serve(bus, StopFlag())
    return 0


def serve_controller(args: argparse.Namespace, bus_config: BusConfig) -> int:
    """`fmrc node dubins-controller NAME`: run one of the bundled controllers in this process."""
    return run_bundled_controller(CONTROLLERS[args.name], bus_config)


def run_session(args: argparse.Namespace, bus_config: BusConfig) -> int:
    """`fmrc run dubins-traffic`: every node as a process; the score table at the end.  With
    ``--teams``, every team's own maestro, monitor, tracker and e-agents in its namespace, all on the
    same trials (one seed), one results file per team and a leaderboard at the end."""
    from .summary import results_table

    teams = parse_teams(args.teams)
    conf = trialconf_from(args)
    results = args.results or default_results_path()
    tracker_argv = [f"--tracker-{k}={getattr(args, 'tracker_' + k.replace('-', '_'))}"
                    for k in ("rate", "noise-xy", "noise-theta", "latency", "dropout")]
    maestro_argv = ["dubins-maestro", "--clock", args.clock, "--period", str(args.period),
                    "--step-budget", str(args.step_budget), "--command-timeout", str(args.command_timeout),
                    "--lost-after", str(args.lost_after), "--start-timeout", str(args.start_timeout),
                    "--eagents", args.eagents, "--tracker", args.tracker, "--monitor", args.monitor, *tracker_argv]
    seed = args.seed if args.seed is not None or not teams or args.instances else secrets.randbits(32)  # teams: the same trials
    names = e_agent_names(conf, args)
    for opt, value in (("trialconf", args.trialconf), ("trials", args.trials), ("seed", seed),
                       ("instances", args.instances)):
        if value is not None:
            maestro_argv += [f"--{opt}", str(value)]
    files = results_per_team(results, teams)
    module = None if args.controller in ("none", "ros2") else CONTROLLERS[args.controller]
    total = None if conf.number_trials is None else conf.number_trials * len(files)
    with Session(bus_config, results, SUMMARY, total, teams=teams, secure_dir=args.secure) as session:
        for team in files:
            ns, suffix = (team or None), (f"-{team}" if team else "")
            if args.monitor == "separate":
                session.node(f"monitor{suffix}", ["dubins-monitor"], namespace=ns)
            if args.tracker == "separate":
                session.node(f"tracker{suffix}", ["dubins-tracker", *tracker_argv], namespace=ns)
            if args.eagents == "hosted":
                session.node(f"eagents{suffix}", ["dubins-eagents"], namespace=ns)
            elif args.eagents == "separate":
                for name in names:
                    session.node(f"eagent-{name}{suffix}", ["dubins-eagent", name], namespace=ns)
        helpers = (["dubins_traffic_monitor"] if args.monitor == "separate" else []) + (
            ["dubins_traffic_tracker"] if args.tracker == "separate" else []) + (
            [EAGENTS_NODE] if args.eagents == "hosted" else [eagent_node(n) for n in names] if args.eagents == "separate"
            else [])
        expected = [f"{team}/{n}" if team else session.watcher.key(n) for team in files for n in helpers]
        # the maestro starts the first trial's clock: every other node must be listening first
        if not _wait_alive(session.watcher, expected, timeout=60, stopping=session.stopping):
            session.console.print(f"[yellow]not every helper node came up; see {session.log_dir}/")
        maestros, controllers = [], []
        for team, path in files.items():
            ns, suffix = (team or None), (f"-{team}" if team else "")
            maestros.append(session.node(f"maestro{suffix}", [*maestro_argv, "--results", path], namespace=ns))
            controllers.append(session.ros2_bridge(PROBLEM_DOMAIN, namespace=ns) if args.controller == "ros2"
                               else session.controller(module, namespace=ns, name=f"controller{suffix}"))
        code = session.play(maestros, controllers)
    for team, path in files.items():
        if Path(path).exists():
            session.print_table(results_table(load(path), title=f"dubins traffic: {team + ': ' if team else ''}{path}"),
                                path)
    if teams:
        print_leaderboard(PROBLEM_DOMAIN, files, args.controller)
    return code


def _wait_alive(bus: Bus, nodes: list[str], timeout: float, stopping: StopFlag) -> bool:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline and not stopping.is_set():
        alive = {a.rsplit("/", 1)[0] for a in bus.alive_nodes(0.5)}
        if all(n in alive for n in nodes):  # node keys, namespace included
            return True
        time.sleep(0.1)
    return False


# -- plotting and scoring (wired to generic commands by the CLI) ------------------

def plot_file(path: str | Path, out: str | Path, trial: int | None = None) -> Path:
    """PNG of an RND (.json / .rnd), a problem instance, or trial `trial` of a results file (None:
    its first played trial)."""
    from .plot import plot_path

    return plot_path(path, out, trial)


def score_files(paths: list[str | Path], rules: str | Path | dict | None = None) -> dict:
    """Scores of results files (``TEAM/CONTROLLER=PATH`` labels are accepted and the label kept):
    per trial, totals, and curves over #e-agents and road size."""
    from .score import score_results

    files = [str(p).split("=", 1)[1] if "=" in str(p) and not Path(p).exists() else p for p in paths]
    return score_results([load(p) for p in files], rules)


def render_score(report: dict, trials: bool = False) -> str:
    from .score import render_report

    return render_report(report, trials=trials)


def report_json(report: dict) -> bytes:
    return json.dumps(report, indent=2).encode()


def register_cli(commands: dict, bus_args) -> None:
    run = commands["run"].add_parser("dubins-traffic", help="traffic network of Dubins cars")
    add_trial_args(run, monitor="maestro")
    add_tracker_args(run)
    run.add_argument("--controller", default=DEFAULT_CONTROLLER, choices=[*CONTROLLERS, "none", "ros2"],
                     help="controller to start (one per team); 'none' waits for external ones, 'ros2' starts "
                          "the ROS 2 bridge for a ROS 2 controller")
    add_team_args(run)
    bus_args(run)
    run.set_defaults(func=run_session)

    node = commands["node"].add_parser("dubins-maestro", help="the Dubins-traffic simulator and trial runner")
    add_trial_args(node)
    add_tracker_args(node)  # for --tracker maestro
    node.add_argument("--monitor-wait", type=float, default=10.0,
                      help="seconds to wait for the monitor's report of a trial before writing it "
                           "(while the monitor is on the bus)")
    bus_args(node)
    node.set_defaults(func=serve_maestro)

    mon = commands["node"].add_parser("dubins-monitor", help="labels and infractions of every car")
    bus_args(mon)
    mon.set_defaults(func=serve_monitor)

    trk = commands["node"].add_parser("dubins-tracker", help="pose tracker emulator for the ego controller")
    add_tracker_args(trk)
    bus_args(trk)
    trk.set_defaults(func=serve_tracker)

    agent = commands["node"].add_parser("dubins-eagent", help="one e-agent (its strategy comes from the instance)")
    agent.add_argument("name")
    bus_args(agent)
    agent.set_defaults(func=serve_eagent)

    host = commands["node"].add_parser("dubins-eagents", help="every e-agent of each trial, in one process")
    bus_args(host)
    host.set_defaults(func=serve_eagent)

    ctl = commands["node"].add_parser("dubins-controller", help="a bundled Dubins-traffic controller")
    ctl.add_argument("name", choices=list(CONTROLLERS))
    bus_args(ctl)
    ctl.set_defaults(func=serve_controller)
