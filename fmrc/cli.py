"""The `fmrc` command."""

from __future__ import annotations

import argparse
import json
import logging
import os
import sys
import time

from . import __version__
from .bus import DEFAULT_ENDPOINT, BusConfig, BusError
from .config import ConfigError
from .results import ResultsError


def _bus_args(p: argparse.ArgumentParser) -> None:
    g = p.add_argument_group("bus")
    g.add_argument("--listen", action="append", default=[], metavar="EP",
                   help=f"Zenoh endpoint to listen on (repeatable), e.g. {DEFAULT_ENDPOINT}")
    g.add_argument("--connect", action="append", default=[], metavar="EP",
                   help="Zenoh endpoint to connect to (repeatable)")
    g.add_argument("--zenoh-config", metavar="FILE", help="Zenoh JSON5 configuration file")
    g.add_argument("--namespace", default="", help="prefix of every key, e.g. team1")


def _bus_config(args: argparse.Namespace, mode: str | None = None) -> BusConfig:
    return BusConfig(listen=args.listen, connect=args.connect, mode=mode, config_file=args.zenoh_config,
                     namespace=args.namespace)


def _setup_logging(verbose: bool = False) -> None:
    logging.basicConfig(level=logging.DEBUG if verbose else logging.INFO, stream=sys.stderr,
                        format="%(asctime)s %(name)s %(levelname)s: %(message)s")


# Each domain's app module registers its own subcommands (run, node, ...) through
# register_cli(commands, bus_args); adding a domain is one line here.
DOMAIN_APPS = [
    "fmrc.domains.integrator_chains.app",
    "fmrc.domains.dubins_traffic.app",
]


def build_parser() -> argparse.ArgumentParser:
    import importlib

    parser = argparse.ArgumentParser(prog="fmrc", description="Formal Methods for Robotics Challenge framework")
    parser.add_argument("--version", action="version", version=f"fmrc {__version__}")
    sub = parser.add_subparsers(dest="command", required=True)

    run = sub.add_parser("run", help="run a whole session: router, runner, controller; print the trial table")
    node = sub.add_parser("node", help="run one node (for multi-machine set-ups)")
    commands = {
        "run": run.add_subparsers(dest="domain", required=True),
        "node": node.add_subparsers(dest="node", required=True),
    }
    for module in DOMAIN_APPS:
        importlib.import_module(module).register_cli(commands, _bus_args)

    router = sub.add_parser("router", help="run a Zenoh router for nodes to meet at")
    router.add_argument("--listen", action="append", default=[], metavar="EP",
                        help=f"endpoint to listen on (default {DEFAULT_ENDPOINT})")
    router.add_argument("--connect", action="append", default=[], metavar="EP", help="other routers to join")
    router.add_argument("--zenoh-config", metavar="FILE")

    nodes = sub.add_parser("nodes", help="list the nodes alive on the bus")
    _bus_args(nodes)

    echo = sub.add_parser("echo", help="print every message on a key (like `ros2 topic echo`)")
    echo.add_argument("name", help="ROS name or key, e.g. /state")
    echo.add_argument("--count", type=int, help="stop after this many messages")
    _bus_args(echo)

    sub.add_parser("schema", help="print the JSON Schema of every message")

    score = sub.add_parser("score", help="score results files: per-trial outcomes, tables, a leaderboard")
    score.add_argument("files", nargs="+", metavar="[TEAM/CONTROLLER=]RESULTS")
    score.add_argument("--rules", metavar="FILE", help="scoring rules (JSON); default: the organisers' 2016 rule")
    score.add_argument("--trials", action="store_true", help="also print every trial's outcome")
    score.add_argument("--json", action="store_true", help="print the report as JSON")

    plot = sub.add_parser("plot", help="a PNG of a road network, a Dubins instance or a trial of a results file")
    plot.add_argument("file", help="RND (.json/.rnd), Dubins problem instance, or results file of either domain")
    plot.add_argument("-o", "--output", required=True, metavar="OUT.png")
    plot.add_argument("-t", "--trial", type=int, default=0, help="trial of a results file (default 0)")

    from .domains.integrator_chains import stat as ic_stat

    stat = sub.add_parser("stat", help="inspect an integrator-chains results file (tdstat's options), "
                                       "check it exactly, plot it, record a rerun replay")
    ic_stat.add_arguments(stat)

    mend = sub.add_parser("mend", help="cut a results file torn by a crash back to its last whole trial")
    mend.add_argument("file")
    from . import report

    report.add_arguments(sub.add_parser("report", help="a static web site of results: leaderboards, every "
                                                       "controller's and trial's page, pictures, replays"))
    return parser


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        return args.func(args) if args.command == "report" else _dispatch(args)
    except (ConfigError, BusError, OSError, ResultsError) as exc:
        # bad input: one line, exit 2; any other exception (a bug) keeps its traceback
        print(f"fmrc {args.command}: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        return 130


def _dispatch(args: argparse.Namespace) -> int:
    if args.command in ("run", "node"):
        if args.command == "node":
            _setup_logging()
        return args.func(args, _bus_config(args))
    if args.command == "router":
        from .bus.router import run_router

        _setup_logging()
        logging.getLogger("fmrc.router").info("router on %s", ", ".join(args.listen or [DEFAULT_ENDPOINT]))
        run_router(BusConfig(listen=args.listen, connect=args.connect, config_file=args.zenoh_config))
        return 0
    if args.command == "nodes":
        from .bus import Bus

        with Bus(_bus_config(args), "fmrc_nodes_cli") as bus:
            time.sleep(0.3)  # let the session learn the tokens already declared
            me = f"{bus.node}/{os.getpid()}@"
            for name in bus.alive_nodes():
                if not name.startswith(me):
                    print(name)
        return 0
    if args.command == "echo":
        return _echo(args)
    if args.command == "schema":
        import importlib

        from .bus import schema

        out = {}
        for module in DOMAIN_APPS:
            app = importlib.import_module(module)
            keys = {}
            for key, kind, msg, reply, what in app.PROTOCOL:
                entry = {"kind": kind, "description": what, "message": schema(msg)}
                if reply is not None:
                    entry["reply"] = schema(reply)
                keys[key] = entry
            out[app.DOMAIN] = keys
        print(json.dumps(out, indent=2))
        return 0
    if args.command == "score":
        return _score(args)
    if args.command == "plot":
        return _plot(args)
    if args.command == "stat":
        from .domains.integrator_chains import stat as ic_stat

        return ic_stat.run(args)
    if args.command == "mend":
        from .results import mend

        kept, dropped = mend(args.file)
        print(f"{args.file}: kept {kept} whole trials, dropped {dropped} bytes of a torn tail")
        return 0
    raise AssertionError(args.command)


def _score(args: argparse.Namespace) -> int:
    """Group the files by problem domain and let each domain score its own."""
    import importlib

    from .results import load

    apps = {app.DOMAIN: app for app in map(importlib.import_module, DOMAIN_APPS)}
    groups: dict[str, list[str]] = {}
    for spec in args.files:
        path = spec.split("=", 1)[1] if "=" in spec and not os.path.exists(spec) else spec
        domain = (load(path).get("trialconf") or {}).get("problem_domain", "integrator_chains")
        if domain not in apps or not hasattr(apps[domain], "score_files"):
            raise ConfigError(f"{path}: no scorer for problem domain {domain!r}")
        groups.setdefault(domain, []).append(spec)
    for domain, specs in groups.items():
        app = apps[domain]
        report = app.score_files(specs, args.rules)
        if args.json:
            print(app.report_json(report).decode())
        else:
            print(f"== {domain}")
            print(app.render_score(report, trials=args.trials))
    return 0


def _plot(args: argparse.Namespace) -> int:
    """Integrator-chains results go to `fmrc stat --traj`; everything else is Dubins traffic's."""
    from pathlib import Path

    data = None
    if Path(args.file).suffix != ".rnd":
        try:
            data = json.loads(Path(args.file).read_text())
        except json.JSONDecodeError as exc:
            raise ConfigError(f"{args.file} is not JSON: {exc}") from None
    if isinstance(data, dict) and (data.get("trialconf") or {}).get("problem_domain", "") == "integrator_chains":
        from .domains.integrator_chains import stat as ic_stat

        ns = argparse.Namespace(file=args.file, trial=args.trial, traj=True, output=args.output, per_trial=False,
                                instance=False, word=False, wordmodrep=False, checksat=False, state="",
                                input="", time=False, rrd=None)
        return ic_stat.run(ns)
    from .domains.dubins_traffic.app import plot_file

    print(plot_file(args.file, args.output))
    return 0


def _echo(args: argparse.Namespace) -> int:
    import threading

    from .bus import Bus

    count = [0]
    done = threading.Event()

    def show(data: bytes) -> None:
        sys.stdout.write(data.decode("utf-8", "replace") + "\n")
        sys.stdout.flush()
        count[0] += 1
        if args.count is not None and count[0] >= args.count:
            done.set()

    with Bus(_bus_config(args), "fmrc_echo") as bus:
        bus.subscribe_raw(args.name, show)
        try:
            done.wait()
        except KeyboardInterrupt:
            pass
    return 0


if __name__ == "__main__":
    sys.exit(main())
