"""Command-line entry points of cart clearing: the runner node, a whole session, the instance plot.

`fmrc run cart-clearing` starts a router, the clearance monitor, the partner (when a trial may
have one), the runner (world and trials) and the controller, shows a progress bar, and prints
the per-trial table.  `fmrc node cart-clearing-runner` runs the runner alone (multi-machine
set-ups); `fmrc node cart-clearing-monitor` and `cart-clearing-partner` run the ``serve`` of
``monitor_node`` and ``partner_node``, imported only when the command runs.
"""

from __future__ import annotations

import argparse
import importlib
import logging
import secrets
import time
from datetime import datetime
from pathlib import Path
from typing import TYPE_CHECKING

from ... import __version__
from ...bus import BusConfig
from ...config import ConfigError
from ...launch import Session, StopFlag, hosted_ros2_bridge_class, serve_runner_node
from ...results import ResultsWriter, load
from .instance import PROBLEM_DOMAIN, InstancesFile, ProblemInstance, TrialsConfig
from .protocol import SUMMARY

if TYPE_CHECKING:  # the session (and zenoh) is imported by the commands that join the bus, not by `fmrc score`
    from ...bus import Bus

log = logging.getLogger("fmrc.cart_clearing")

CONTROLLERS = {"reference": "fmrc.controllers.cart_clearing.reference"}
DEFAULT_CONTROLLER = "reference"
# the nodes the other modules of the domain bring: (module, node name on the bus, `fmrc node` command)
MONITOR = ("fmrc.domains.cart_clearing.monitor_node", "cart_clearing_monitor", "cart-clearing-monitor")
PARTNER = ("fmrc.domains.cart_clearing.partner_node", "cart_clearing_partner", "cart-clearing-partner")
RUNNER_COMMAND = "cart-clearing-runner"


def trialconf_from(args: argparse.Namespace) -> TrialsConfig:
    conf = TrialsConfig.load(args.trialconf) if args.trialconf else TrialsConfig(number_trials=1)
    if args.trials is not None:
        if args.trials < 0:
            raise ConfigError("--trials must be >= 0")
        conf = TrialsConfig.from_json({**conf.to_dict(), "number_trials": args.trials}, "--trials")
    return conf


def instances_from(args: argparse.Namespace) -> list[ProblemInstance]:
    return InstancesFile.load(args.instances).instances if args.instances else []


def add_trial_args(p: argparse.ArgumentParser) -> None:
    p.add_argument("--trialconf", help="trials configuration (JSON, docs/configuration.md)")
    p.add_argument("--instances", help="instances file: the carts every team plays, trial k gets instance k mod N")
    p.add_argument("--trials", type=int, help="number of trials (overrides number_trials)")
    p.add_argument("--seed", type=int, help="seed of every draw (default: random, recorded)")
    p.add_argument("--clock", choices=["realtime", "lockstep"], default="realtime")
    p.add_argument("--step-budget", type=float, default=0.2,
                   help="lockstep: wall seconds to wait for the controller's (and partner's) answer to a state")
    p.add_argument("--lost-after", type=float, default=10.0,
                   help="lockstep: wall seconds of consecutive expired step budgets without a command after "
                        "which the trial ends as controller_lost (0: never)")
    p.add_argument("--start-timeout", type=float, default=600.0,
                   help="seconds a trial on offer waits for START before the session ends (0: for ever)")
    p.add_argument("--results", help="results file (default results/cart_clearing-<date>.json)")


def default_results_path() -> str:
    return f"results/cart_clearing-{datetime.now().strftime('%Y%m%d-%H%M%S')}.json"


def serve_runner(args: argparse.Namespace, bus_config: BusConfig) -> int:
    """`fmrc node cart-clearing-runner`: serve trials until the last is recorded or a signal arrives."""
    from ...bus import Bus
    from .node import RUNNER_NODE, CartNode
    from .runner import CartCore

    if args.ros2:
        hosted_ros2_bridge_class()  # no rclpy here: said before anything is opened
    conf = trialconf_from(args)
    instances = instances_from(args)
    seed = args.seed if args.seed is not None else secrets.randbits(32)
    for opt in ("lost_after", "start_timeout", "monitor_wait", "step_budget"):
        if not getattr(args, opt) >= 0:
            raise ConfigError(f"--{opt.replace('_', '-')} must be >= 0, got {getattr(args, opt)}")
    header = {"problem_domain": "cart_clearing", "trialconf": conf.to_dict(), "seed": seed, "clock": args.clock,
              "start_timeout": args.start_timeout, "generator": "fmrc " + __version__,
              "instances_file": args.instances}
    if args.clock == "lockstep":
        header.update(step_budget=args.step_budget, lost_after=args.lost_after)
    bus = Bus(bus_config, RUNNER_NODE)
    try:
        # the partner's cells and takes are accepted from the partner's node only
        core = CartCore(conf, seed, conf.number_trials, args.clock, instances=instances,
                        partner_prefix=bus.key(PARTNER[1]) + "/")
        writer = ResultsWriter(args.results or default_results_path(), header)
        node = CartNode(bus, core, writer, args.step_budget, monitor_wait=args.monitor_wait,
                        lost_after=args.lost_after, start_timeout=args.start_timeout)
    except Exception:
        bus.close()
        raise
    log.info("cart-clearing runner ready: seed %d, %s clock, results in %s", seed, args.clock, writer.path)
    serve_runner_node(bus, node, log, "cart-clearing runner", ros2_domain=PROBLEM_DOMAIN if args.ros2 else None)
    core.world.close()
    return node.exit_code


def _may_have_partner(conf: TrialsConfig, instances: list[ProblemInstance]) -> bool:
    if instances:
        return any(i.partner.strategy != "none" for i in instances)
    return any(s != "none" for s in conf.partner_strategies)


def run_session(args: argparse.Namespace, bus_config: BusConfig) -> int:
    """`fmrc run cart-clearing`: monitor, partner, runner and controller as processes; the table at the end."""
    from .summary import results_table

    conf = trialconf_from(args)
    instances = instances_from(args)
    total = conf.number_trials
    results = args.results or default_results_path()
    runner_argv = [RUNNER_COMMAND, "--results", results, "--clock", args.clock, "--step-budget", str(args.step_budget),
                   "--lost-after", str(args.lost_after), "--start-timeout", str(args.start_timeout),
                   "--monitor-wait", str(args.monitor_wait)]
    for opt in ("trialconf", "trials", "seed", "instances"):
        if getattr(args, opt) is not None:
            runner_argv += [f"--{opt}", str(getattr(args, opt))]
    with Session(bus_config, results, SUMMARY, total) as session:
        helpers = []
        session.node("monitor", [MONITOR[2]])
        helpers.append(MONITOR[1])
        if _may_have_partner(conf, instances):
            session.node("partner", [PARTNER[2]])
            helpers.append(PARTNER[1])
        # the runner starts the first trial's clock: every helper must be listening first
        if not _wait_alive(session.watcher, helpers, timeout=60, stopping=session.stopping):
            session.console.print(f"[yellow]not every helper node came up; see {session.log_dir}/")
        hosted = args.controller == "ros2" and args.ros2_bridge == "hosted"
        runner = session.node("runner", runner_argv, ros2=hosted)
        if args.controller == "ros2":  # the bridge plays; a ROS 2 node behind it is the controller
            controller = None if hosted else session.ros2_bridge(PROBLEM_DOMAIN)
        else:
            controller = session.controller(None if args.controller == "none"
                                            else CONTROLLERS.get(args.controller, args.controller))
        code = session.play(runner, controller)
    if Path(results).exists():
        session.print_table(results_table(load(results), title=f"cart clearing: {results}"))
    return code


def _wait_alive(bus: Bus, nodes: list[str], timeout: float, stopping: StopFlag) -> bool:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline and not stopping.is_set():
        alive = {a.rsplit("/", 1)[0] for a in bus.alive_nodes(0.5)}
        if all(bus.key(n) in alive for n in nodes):
            return True
        time.sleep(0.1)
    return False


def register_cli(commands: dict, bus_args) -> None:
    run = commands["run"].add_parser("cart-clearing", help="factory cart clearing (an arm sorts carts into bins)")
    add_trial_args(run)
    run.add_argument("--monitor-wait", type=float, default=10.0,
                     help="seconds to wait for the monitor's report of a trial before writing it")
    run.add_argument("--controller", default=DEFAULT_CONTROLLER, metavar="NAME|MODULE|none|ros2",
                     help=f"controller to start: {', '.join(CONTROLLERS)}, a Python module run as a process, "
                          "'none' to wait for an external one, or 'ros2' to start the ROS 2 bridge for a ROS 2 controller")
    run.add_argument("--ros2-bridge", choices=("hosted", "process"), default="hosted",
                     help="--controller ros2: the bridge hosted in the runner's process, on its Zenoh session "
                          "(default; the runner then runs in the ROS 2 environment), or a process of its own")
    bus_args(run)
    run.set_defaults(func=run_session)

    node = commands["node"].add_parser(RUNNER_COMMAND, help="the cart-clearing world and trial runner")
    add_trial_args(node)
    node.add_argument("--monitor-wait", type=float, default=10.0,
                      help="seconds to wait for the monitor's report of a trial before writing it "
                           "(while the monitor is on the bus)")
    node.add_argument("--ros2", action="store_true",
                      help="host the ROS 2 bridge on the runner's own session (needs the ROS 2 environment: "
                           "`make ros2`, .venv-ros2/bin/fmrc): a ROS 2 controller plays with no bridge process")
    bus_args(node)
    node.set_defaults(func=serve_runner)

    # registering a command imports nothing of its node: `fmrc --help` and the offline commands must
    # run without python-fcl (the clearance geometry) and without zenoh
    for (module, _, command), text in ((MONITOR, "clearance monitor of cart clearing"),
                                       (PARTNER, "the partner sharing the cart (its own process)")):
        p = commands["node"].add_parser(command, help=text)
        bus_args(p)
        p.set_defaults(func=_serve_with(module))


def _serve_with(module: str):
    def serve(args: argparse.Namespace, bus_config: BusConfig) -> int:
        return importlib.import_module(module).serve(args, bus_config)
    return serve
