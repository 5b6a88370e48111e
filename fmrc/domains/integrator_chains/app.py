"""Command-line entry points of integrator chains: the runner node and a whole session."""

from __future__ import annotations

import argparse
import json
import logging
import os
import secrets
import threading
from datetime import datetime
from pathlib import Path

from ... import __version__
from ...bus import BusConfig
from ...config import ConfigError
from ...launch import (
    Session,
    add_team_args,
    hosted_ros2_bridge_class,
    parse_teams,
    print_leaderboard,
    results_per_team,
    run_bundled_controller,
    serve_runner_node,
)
from ...results import ResultsWriter, load
from .instance import ProblemInstance, TrialsConfig
from .protocol import SUMMARY
from .runner import DynamaestroCore, InputPolicy, generated_source, listed_source

log = logging.getLogger("fmrc.dynamaestro")
NAME = "integrator_chains"

CONTROLLERS = {
    "reference": "fmrc.controllers.integrator_chains.reference",
    "honest": "fmrc.controllers.integrator_chains.honest",
    "example": "fmrc.controllers.example_zenoh_json",
}
DEFAULT_CONTROLLER = "reference"
# seconds to wait for a START: a bundled controller asks within moments of a trial being ready;
# an external one may have to be started by hand
START_TIMEOUT_BUNDLED = 60.0
START_TIMEOUT = 600.0


def add_trial_args(p: argparse.ArgumentParser) -> None:
    p.add_argument("--trialconf", help="trials configuration (JSON, reference version 0); default: the reference's defaults")
    p.add_argument("--trials", type=int, help="number of trials (overrides number_trials)")
    p.add_argument("--seed", type=int, help="seed of the instance generator (default: random, recorded)")
    p.add_argument("--instances", help="run these instances in order: a JSON list of instances or a results file")
    p.add_argument("--clock", choices=["realtime", "lockstep"], default="realtime")
    p.add_argument("--step-budget", type=float, default=0.2,
                   help="lockstep: seconds to wait for the controller's input after each state (default 0.2)")
    p.add_argument("--lost-after", type=float, default=10.0,
                   help="lockstep: a controller that answers no state for this many seconds (every budget "
                        "expired) is lost: the trial ends as controller_lost (default 10; 0: never)")
    p.add_argument("--start-timeout", type=float,
                   help="end the session when no START comes within this many seconds of a trial being ready "
                        f"(default: {START_TIMEOUT_BUNDLED:g} with a bundled controller, {START_TIMEOUT:g} "
                        "otherwise; 0: wait for ever)")
    p.add_argument("--input-policy", choices=[p.value for p in InputPolicy], default="apply",
                   help="what to do with an input outside U (always recorded as a violation)")
    p.add_argument("--results", help="results file (default results/integrator_chains-<date>.json)")
    p.add_argument("--no-rt-priority", dest="rt_priority", action="store_false",
                   help="real-time clock: do not ask for the SCHED_FIFO scheduler for the stepping thread")


def default_results_path() -> str:
    return f"results/integrator_chains-{datetime.now().strftime('%Y%m%d-%H%M%S')}.json"


def load_instances(path: str) -> list[ProblemInstance]:
    try:
        data = json.loads(Path(path).read_text())
    except (OSError, json.JSONDecodeError) as exc:
        raise ConfigError(f"cannot read instances from {path}: {exc}") from None
    if isinstance(data, dict) and "trials" in data:
        data = [t["problem_instance"] for t in data["trials"]]
    if not isinstance(data, list) or not data:
        raise ConfigError(f"{path}: expected a non-empty JSON list of instances or a results file")
    return [ProblemInstance.from_json(obj) for obj in data]


def _realtime_priority() -> str:
    """Ask Linux to run the runner's threads under SCHED_FIFO, so that other processes on a busy
    machine cannot delay a step by a time slice.  Zenoh's threads (which run the callbacks that
    take the GIL) get it too, one level below the stepping thread: a callback preempted while
    holding the GIL would otherwise hold up the step.  Without the privilege (not root, no
    CAP_SYS_NICE) the run goes on with the normal scheduler."""
    try:
        for tid in map(int, os.listdir("/proc/self/task")):
            if tid != threading.get_native_id():
                os.sched_setscheduler(tid, os.SCHED_FIFO, os.sched_param(9))
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(10))
        return "SCHED_FIFO"
    except (AttributeError, PermissionError, OSError) as exc:
        log.info("stepping under the normal scheduler (SCHED_FIFO not granted: %s)", exc)
        return "normal"


def serve_runner(args: argparse.Namespace, bus_config: BusConfig) -> int:
    """`fmrc node dynamaestro`: serve trials until the last is recorded or a signal arrives."""
    from ...bus import Bus  # the session (and zenoh) only for the commands that join the bus
    from .node import DynamaestroNode

    if args.ros2:
        hosted_ros2_bridge_class()  # no rclpy here: said before anything is opened
    conf = TrialsConfig.load(args.trialconf) if args.trialconf else TrialsConfig()
    if args.trials is not None:
        if args.trials < 0:
            raise ConfigError("--trials must be >= 0")
        conf.number_trials = args.trials
    seed = args.seed if args.seed is not None else secrets.randbits(32)
    if args.instances:
        instances = load_instances(args.instances)
        source = listed_source(instances, conf, seed)
        if conf.number_trials is None:
            conf.number_trials = len(instances)
    else:
        source = generated_source(conf, seed)
    core = DynamaestroCore(source, conf.number_trials, args.clock, InputPolicy(args.input_policy),
                           max_execution_time=conf.max_execution_time)  # range-checked by TrialsConfig
    header = {"trialconf": conf.to_json(), "seed": seed, "clock": args.clock,
              "input_policy": args.input_policy, "generator": "fmrc " + __version__}
    if args.clock == "lockstep":
        header["step_budget"] = args.step_budget
        header["lost_after"] = args.lost_after
    bus = Bus(bus_config, "dynamaestro")
    if args.clock == "realtime":  # after the session opened: its threads exist now
        header["scheduler"] = _realtime_priority() if args.rt_priority else "normal"
    try:
        writer = ResultsWriter(args.results or default_results_path(), header)
        start_timeout = START_TIMEOUT if args.start_timeout is None else args.start_timeout
        node = DynamaestroNode(bus, core, writer, args.step_budget, lost_after=args.lost_after or None,
                               start_timeout=start_timeout or None)
    except Exception:
        bus.close()
        raise
    log.info("dynamaestro ready: seed %d, %s clock, results in %s", seed, args.clock, writer.path)
    serve_runner_node(bus, node, log, "dynamaestro", ros2_domain=NAME if args.ros2 else None)
    return node.exit_code  # EXIT_NO_START (3) when no START came within --start-timeout


def run_session(args: argparse.Namespace, bus_config: BusConfig) -> int:
    """`fmrc run integrator-chains`: router, runner and controller as processes; a table at the end.
    With ``--teams``, one runner and one controller per team, each in the team's namespace, all on
    the same instances (one seed), one results file per team and a leaderboard at the end."""
    from .summary import results_table

    teams = parse_teams(args.teams)
    results = args.results or default_results_path()
    number = args.trials
    if number is None and args.trialconf:
        number = TrialsConfig.load(args.trialconf).number_trials
    if number is None and args.instances:
        number = len(load_instances(args.instances))
    start_timeout = args.start_timeout
    if start_timeout is None:
        start_timeout = START_TIMEOUT if args.controller in ("none", "ros2") else START_TIMEOUT_BUNDLED
    runner_argv = ["dynamaestro", "--clock", args.clock, "--step-budget",
                   str(args.step_budget), "--input-policy", args.input_policy, "--lost-after", str(args.lost_after),
                   "--start-timeout", str(start_timeout)]
    if not args.rt_priority:
        runner_argv.append("--no-rt-priority")
    seed = args.seed
    if teams and seed is None and not args.instances:
        seed = secrets.randbits(32)  # one seed: every team plays the same instances
    for opt, value in (("trialconf", args.trialconf), ("trials", args.trials), ("seed", seed),
                       ("instances", args.instances)):
        if value is not None:
            runner_argv += [f"--{opt}", str(value)]
    files = results_per_team(results, teams)
    module = None if args.controller in ("none", "ros2") else CONTROLLERS[args.controller]
    total = None if number is None else number * len(files)
    with Session(bus_config, results, SUMMARY, total, teams=teams, secure_dir=args.secure) as session:
        runners, controllers = [], []
        for team, path in files.items():
            suffix = f"-{team}" if team else ""
            ns = team if team else None
            hosted = args.controller == "ros2" and args.ros2_bridge == "hosted"
            runners.append(session.node(f"dynamaestro{suffix}", [*runner_argv, "--results", path], namespace=ns,
                                        ros2=hosted))
            if args.controller == "ros2":
                controllers.append(None if hosted else session.ros2_bridge(NAME, namespace=ns))
            else:
                controllers.append(session.controller(module, namespace=ns, name=f"controller{suffix}"))
        code = session.play(runners, controllers)
    for team, path in files.items():
        if Path(path).exists():
            session.print_table(results_table(load(path), title=f"integrator chains: {team + ': ' if team else ''}{path}"), path)
    if teams:
        print_leaderboard(NAME, files, args.controller)
    return code


def serve_controller(args: argparse.Namespace, bus_config: BusConfig) -> int:
    """`fmrc node ic-controller NAME`: run one of the bundled controllers in this process."""
    return run_bundled_controller(CONTROLLERS[args.name], bus_config)


def register_cli(commands: dict, bus_args) -> None:
    run = commands["run"].add_parser("integrator-chains", help="scaling chains of integrators")
    add_trial_args(run)
    run.add_argument("--controller", default=DEFAULT_CONTROLLER, choices=[*CONTROLLERS, "none", "ros2"],
                     help="controller to start (one per team); 'none' waits for external ones, 'ros2' starts "
                          "the ROS 2 bridge for a ROS 2 controller")
    run.add_argument("--ros2-bridge", choices=("hosted", "process"), default="hosted",
                     help="--controller ros2: the bridge hosted in the runner's process, on its Zenoh session "
                          "(default; the runner then runs in the ROS 2 environment), or a process of its own")
    add_team_args(run)
    bus_args(run)
    run.set_defaults(func=run_session)

    node = commands["node"].add_parser("dynamaestro", help="the integrator-chains trial runner")
    add_trial_args(node)
    node.add_argument("--ros2", action="store_true",
                      help="host the ROS 2 bridge on the runner's own session (needs the ROS 2 environment: "
                           "`make ros2`, .venv-ros2/bin/fmrc): a ROS 2 controller plays with no bridge process")
    bus_args(node)
    node.set_defaults(func=serve_runner)

    ctl = commands["node"].add_parser("ic-controller", help="a bundled integrator-chains controller")
    ctl.add_argument("name", choices=list(CONTROLLERS))
    bus_args(ctl)
    ctl.set_defaults(func=serve_controller)
