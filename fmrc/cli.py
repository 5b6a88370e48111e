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


def _register_domains(commands: dict, wanted: tuple[str, str] | None = None) -> list[str]:
    """Let every domain add its subcommands (run, node, ...); a domain whose optional dependency
    is missing keeps its commands, which then say what to install.  `wanted`: the (command, name)
    about to run, e.g. ("node", "dubins-monitor"); when a built-in domain provides it, neither the
    built-in domains after it nor the third-party ones are imported (a node starts sooner).
    Returns one line per domain that cannot run, for the help text."""
    from .domains import registry

    registered: set[str] = set()
    lines: list[str] = []
    if wanted is not None:
        for domain in registry.builtin_domains():
            if isinstance(domain, registry.Domain):
                lines += _register((domain,), commands, registered)
            if wanted[1] in commands[wanted[0]].choices:
                return lines
    lines = [f"{b.name}: broken: {b.reason}" for b in registry.broken()] + lines
    return lines + _register(registry.domains(), commands, registered)


def _register(domains: tuple, commands: dict, registered: set[str]) -> list[str]:
    """Register each domain not yet in `registered`; the lines of those that cannot run."""
    lines = []
    for domain in domains:
        if domain.name in registered:
            continue
        registered.add(domain.name)
        before = {command: set(action.choices) for command, action in commands.items()}
        domain.register_cli(commands, _bus_args)
        reason = domain.unavailable_reason()
        if reason is None:
            continue
        lines.append(f"{domain.name}: {reason}")
        for command, names in before.items():
            parsers = commands[command].choices
            for name in set(parsers) - names:
                parsers[name].set_defaults(func=_unavailable(f"{command} {name}", domain.name, reason))
    return lines


def _unavailable(command: str, domain: str, reason: str):
    def refuse(args: argparse.Namespace, bus_config: BusConfig) -> int:
        print(f"fmrc {command}: error: the {domain} domain {reason}", file=sys.stderr)
        return 2

    return refuse


# commands that concern no domain: their start (a session's router) does not look for any
_DOMAINLESS = ("router", "secure", "nodes", "echo", "mend")


def _wanted(argv: list[str] | None) -> tuple[str, str] | None:
    """("run"|"node", NAME) when `argv` asks for a domain's command, else None (every domain is needed)."""
    if argv is None or len(argv) < 2 or argv[0] not in ("run", "node") or argv[1].startswith("-"):
        return None
    return argv[0], argv[1]


def build_parser(argv: list[str] | None = None) -> argparse.ArgumentParser:
    """The whole command line; given the `argv` it will parse, only what that command needs is loaded
    (a node starts in less time), and the help of every command still lists every domain."""
    parser = argparse.ArgumentParser(prog="fmrc", description="Formal Methods for Robotics Challenge framework",
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--version", action="version", version=f"fmrc {__version__}")
    sub = parser.add_subparsers(dest="command", required=True)

    run = sub.add_parser("run", help="run a whole session: router, runner, controller; print the trial table")
    node = sub.add_parser("node", help="run one node (for multi-machine set-ups)")
    commands = {
        "run": run.add_subparsers(dest="domain", required=True),
        "node": node.add_subparsers(dest="node", required=True),
    }
    domainless = bool(argv) and argv[0] in _DOMAINLESS
    unavailable = [] if domainless else _register_domains(commands, _wanted(argv))
    if unavailable:
        parser.epilog = "unavailable domains (see `fmrc domains`):\n" + "\n".join(f"  {line}" for line in unavailable)

    router = sub.add_parser("router", help="run a Zenoh router for nodes to meet at")
    router.add_argument("--listen", action="append", default=[], metavar="EP",
                        help=f"endpoint to listen on (default {DEFAULT_ENDPOINT})")
    router.add_argument("--connect", action="append", default=[], metavar="EP", help="other routers to join")
    router.add_argument("--zenoh-config", metavar="FILE")

    secure = sub.add_parser("secure", help="a competition across machines: certificates, credentials, access control")
    secure_sub = secure.add_subparsers(dest="secure_command", required=True)
    init = secure_sub.add_parser("init", help="write the router's, the organiser's and every team's Zenoh configuration")
    init.add_argument("--teams", required=True, help="comma-separated team names (each team's namespace and user)")
    init.add_argument("--endpoint", required=True, metavar="tls/HOST:PORT",
                      help="where teams connect to the router (HOST is in the router's certificate)")
    init.add_argument("--listen", metavar="EP", help="where the router listens, if not --endpoint (e.g. tls/0.0.0.0:7447)")
    init.add_argument("--mtls", action="store_true",
                      help="mutual TLS: each team also presents its certificate (common name = team)")
    init.add_argument("--out", required=True, metavar="DIR")

    nodes = sub.add_parser("nodes", help="list the nodes alive on the bus")
    _bus_args(nodes)

    echo = sub.add_parser("echo", help="print every message on a key (like `ros2 topic echo`)")
    echo.add_argument("name", help="ROS name or key, e.g. /state")
    echo.add_argument("--count", type=int, help="stop after this many messages")
    _bus_args(echo)

    sub.add_parser("schema", help="print the JSON Schema of every message")

    from .bridge_ros import app as bridge_app

    bridges = sub.add_parser("bridge", help="bridges to other middleware").add_subparsers(dest="bridge", required=True)
    ros2 = bridges.add_parser("ros2", help="relay a domain's keys to ROS 2 (rclpy controllers play through it)")
    bridge_app.add_arguments(ros2)
    _bus_args(ros2)
    ros2.set_defaults(func=bridge_app.run)

    score = sub.add_parser("score", help="score results files: per-trial outcomes, tables, a leaderboard")
    score.add_argument("files", nargs="+", metavar="[TEAM/CONTROLLER=]RESULTS")
    score.add_argument("--rules", metavar="FILE", help="scoring rules (JSON); default: the organisers' 2016 rule")
    score.add_argument("--trials", action="store_true", help="also print every trial's outcome")
    score.add_argument("--json", action="store_true", help="print the report as JSON")

    plot = sub.add_parser("plot", help="a PNG of a road network, a Dubins instance or a trial of a results file")
    plot.add_argument("file", help="RND (.json/.rnd), Dubins problem instance, or results file of either domain")
    plot.add_argument("-o", "--output", required=True, metavar="OUT.png")
    plot.add_argument("-t", "--trial", type=int, default=0, help="trial of a results file (default 0)")

    # a stat command's options import its implementation: added only when `fmrc stat` is what runs
    stat_options = argv is None or argv[:1] == ["stat"]
    stats = []
    if not domainless and (stat_options or not _wanted(argv)):
        from .domains import registry

        stats = [d for d in registry.domains() if d.stat is not None]
    if len(stats) == 1:
        stat = sub.add_parser("stat", help=stats[0].stat.help)
        if stat_options:
            stats[0].stat.add_arguments(stat)
        stat.set_defaults(stat=stats[0].stat.run)
    elif stats:  # one `fmrc stat DOMAIN ...` per domain that has one
        by_domain = sub.add_parser("stat", help="inspect a results file").add_subparsers(dest="stat_domain",
                                                                                         required=True)
        for domain in stats:
            stat = by_domain.add_parser(domain.name, help=domain.stat.help)
            if stat_options:
                domain.stat.add_arguments(stat)
            stat.set_defaults(stat=domain.stat.run)

    sub.add_parser("domains", help="list the problem domains and whether each can run here")

    mend = sub.add_parser("mend", help="cut a results file torn by a crash back to its last whole trial")
    mend.add_argument("file")
    from . import report

    report.add_arguments(sub.add_parser("report", help="a static web site of results: leaderboards, every "
                                                       "controller's and trial's page, pictures, replays"))
    return parser


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else list(argv)
    parser = build_parser(argv)
    args = parser.parse_args(argv)
    if args.command not in ("run", "node", "router"):
        # these take signals over themselves (StopFlag; a bundled controller's KeyboardInterrupt);
        # every other command is a plain program from here: Ctrl-C raises KeyboardInterrupt
        from .launch import end_startup_guard

        end_startup_guard()
    try:
        return args.func(args) if args.command == "report" else _dispatch(args)
    except (ConfigError, BusError, OSError, ResultsError) as exc:
        # bad input: one line, exit 2; any other exception (a bug) keeps its traceback
        print(f"fmrc {args.command}: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        return 130


def _dispatch(args: argparse.Namespace) -> int:
    if args.command in ("run", "node", "bridge"):
        if args.command == "node":
            _setup_logging()
        return args.func(args, _bus_config(args))
    if args.command == "router":
        from .bus.router import run_router

        _setup_logging()
        from .bus.config import config_endpoints

        listen = args.listen or (config_endpoints(args.zenoh_config, "listen") if args.zenoh_config else [])
        logging.getLogger("fmrc.router").info("router on %s", ", ".join(listen or [DEFAULT_ENDPOINT]))
        run_router(BusConfig(listen=args.listen, connect=args.connect, config_file=args.zenoh_config))
        return 0
    if args.command == "secure":
        return _secure_init(args)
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
        return _schema()
    if args.command == "domains":
        return _domains()
    if args.command == "score":
        return _score(args)
    if args.command == "plot":
        return _plot(args)
    if args.command == "stat":
        return _stat(args)
    if args.command == "mend":
        from .results import mend

        kept, dropped = mend(args.file)
        print(f"{args.file}: kept {kept} whole trials, dropped {dropped} bytes of a torn tail")
        return 0
    raise AssertionError(args.command)


def _secure_init(args: argparse.Namespace) -> int:
    from .secure.setup import init

    written = init(args.out, [t.strip() for t in args.teams.split(",") if t.strip()], args.endpoint,
                   listen=args.listen, mtls=args.mtls)
    print(f"router:    fmrc router --zenoh-config {written.router}")
    print(f"organiser: --zenoh-config {written.organiser}")
    for team, path in written.teams.items():
        print(f"team {team}: hand over {path} (namespace {team}); keep it private")
    return 0


def _schema() -> int:
    """Every domain's keys: who sends and receives each, and the JSON Schema of its messages."""
    from .bus import schema
    from .domains import registry

    out = {}
    for domain in registry.domains():
        keys = {}
        for e in domain.protocol:
            entry = {"kind": e.kind, "direction": e.direction, "latched": e.latched, "service": e.service,
                     "lockstep_only": e.lockstep_only, "organiser_only": e.organiser_only,
                     "description": e.description, "message": schema(e.message)}
            if e.reply is not None:
                entry["reply"] = schema(e.reply)
            keys[e.key] = entry
        out[domain.name] = keys
    print(json.dumps(out, indent=2))
    return 0


def _domains() -> int:
    from .domains import registry

    width = max((len(d.name) for d in (*registry.domains(), *registry.broken())), default=0)
    for domain in registry.domains():
        reason = domain.unavailable_reason()
        print(f"{domain.name:<{width}}  {'available' if reason is None else 'unavailable':<11}  {domain.summary}")
        if reason is not None:
            print(f"{'':<{width}}  {reason}")
    for b in registry.broken():
        print(f"{b.name:<{width}}  {'broken':<11}  {b.reason}")
    return 0


def _score(args: argparse.Namespace) -> int:
    """Group the files by problem domain and let each domain score its own."""
    from .domains import registry
    from .results import load

    groups: dict[str, list[str]] = {}
    for spec in args.files:
        path = spec.split("=", 1)[1] if "=" in spec and not os.path.exists(spec) else spec
        domain = registry.find(name := registry.problem_domain(load(path)))
        if domain is None or domain.scorer is None:
            raise ConfigError(f"{path}: no scorer for problem domain {name!r}")
        groups.setdefault(domain.name, []).append(spec)
    for name, specs in groups.items():
        scorer = registry.find(name).scorer
        report = scorer.score_files(specs, args.rules)
        if args.json:
            print(scorer.report_json(report).decode())
        else:
            print(f"== {name}")
            print(scorer.render(report, trials=args.trials))
    return 0


def _stat(args: argparse.Namespace) -> int:
    """A results file of another domain than the stat command's: its replay hook answers --rrd."""
    from .domains import registry
    from .results import load

    name = registry.problem_domain(load(args.file))
    domain = registry.find(name)
    if domain is None or domain.stat is not None or getattr(args, "stat_domain", None):
        return args.stat(args)
    if domain.replay is None or not getattr(args, "rrd", None) or args.trial is None:
        raise ConfigError(f"{args.file} is a {name} results file: fmrc stat offers it only -t N --rrd OUT "
                          "(and fmrc plot FILE -t N -o OUT.png, fmrc score FILE)")
    return domain.replay(args.file, args.trial, args.rrd)


def _plot(args: argparse.Namespace) -> int:
    """The first domain that recognises the file plots it."""
    from pathlib import Path

    from .domains import registry

    path = Path(args.file)
    data, not_json = None, None
    try:
        data = json.loads(path.read_bytes())
    except (json.JSONDecodeError, UnicodeDecodeError) as exc:
        not_json = exc
    for domain in registry.domains():
        if domain.plotter is not None and domain.plotter.accepts(path, data):
            return domain.plotter.plot(args.file, args.output, args.trial)
    if not_json is not None:
        raise ConfigError(f"{args.file} is not JSON: {not_json}")
    raise ConfigError(f"{args.file}: no problem domain plots this file")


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
