"""The contract a problem domain fulfils: what `fmrc` needs to know of it, in one typed value.

A domain package exposes one `Domain` (by convention `DOMAIN` in its `domain.py`) and
registers it under the entry-point group ``fmrc.domains`` (see `fmrc.domains.registry`).
Everything but the name, the docs title, a summary, the protocol table and the CLI registration is
optional: a domain without a scorer simply is not offered to `fmrc score`.

The module imports nothing heavy: `fmrc --help` reads every domain's spec, so hooks import
their implementation when called.
"""

from __future__ import annotations

import argparse
import importlib.util
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

# Who takes part in a trial; a protocol entry names its sender and its receivers among these.
ROLES = ("runner", "controller", "organiser", "monitor", "tracker", "e-agent")

# register_cli(commands, bus_args): `commands` maps "run" and "node" to argparse sub-parser
# actions; `bus_args(parser)` adds the bus options.  Each command sets its `func(args, bus_config)`.
RegisterCli = Callable[[dict[str, Any], Callable[[argparse.ArgumentParser], None]], None]


@dataclass(frozen=True)
class ProtocolEntry:
    """One key of a domain's wire protocol.

    `senders` publish the topic or call the service; `receivers` subscribe or serve it.
    `latched`: a late subscriber gets the last value (Zenoh querier / ROS transient local).
    `lockstep_only`: published only under the lockstep clock.
    `ros_type`: the ROS 2 type the bridge (fmrc/bridge_ros) carries it as, e.g.
    ``dynamaestro/srv/MMode``; None: the bridge's table decides by the message type.
    `organiser_only`: ground truth meant for the organiser's nodes (runner, monitor, tracker,
    e-agents), not for a competitor's controller: docs/protocol.md marks it, monitors record who
    subscribed to it, and access control (`fmrc secure init`) refuses it to controllers."""

    key: str
    message: type
    senders: tuple[str, ...]
    receivers: tuple[str, ...]
    description: str
    reply: type | None = None
    service: bool = False
    latched: bool = False
    lockstep_only: bool = False
    ros_type: str | None = None
    organiser_only: bool = False

    def __post_init__(self) -> None:
        for role in (*self.senders, *self.receivers):
            if role not in ROLES:
                raise ValueError(f"{self.key}: unknown role {role!r}; roles are {', '.join(ROLES)}")
        if not self.senders or not self.receivers:
            raise ValueError(f"{self.key}: a key needs senders and receivers")
        if self.service != (self.reply is not None):
            raise ValueError(f"{self.key}: a service has a reply type and a topic has none")
        if self.service and self.latched:
            raise ValueError(f"{self.key}: a service cannot be latched")

    @property
    def direction(self) -> str:
        """E.g. ``runner -> controller, monitor``."""
        return f"{', '.join(self.senders)} -> {', '.join(self.receivers)}"

    @property
    def kind(self) -> str:
        """``service``, ``topic``, ``topic, latched``, ``topic, latched (lockstep only)``."""
        if self.service:
            return "service"
        return ("topic" + (", latched" if self.latched else "") + (" (lockstep only)" if self.lockstep_only else "")
                + (", organiser only" if self.organiser_only else ""))


@dataclass(frozen=True)
class Requirement:
    """An optional dependency a domain's live commands (run, node) need: importable `module`,
    installed as `package` by the extra `extra` of fmrc."""

    module: str
    package: str
    extra: str

    def installed(self) -> bool:
        try:
            return importlib.util.find_spec(self.module) is not None
        except (ImportError, ValueError):  # an import hook refusing it, a broken parent package
            return False

    @property
    def install_command(self) -> str:
        return f"pip install 'fmrc[{self.extra}]'"


@dataclass(frozen=True)
class Scorer:
    """`fmrc score`: score_files(specs, rules) -> report; render(report, trials) -> text;
    report_json(report) -> bytes.  `specs` are ``[TEAM/CONTROLLER=]PATH`` strings."""

    score_files: Callable[[Sequence[str], str | None], Any]
    render: Callable[..., str]
    report_json: Callable[[Any], bytes]


@dataclass(frozen=True)
class StatCommand:
    """`fmrc stat`: inspect a results file of the domain; add_arguments adds the positional
    `file` and the options; run(args) -> exit code."""

    help: str
    add_arguments: Callable[[argparse.ArgumentParser], None]
    run: Callable[[argparse.Namespace], int]


@dataclass(frozen=True)
class Plotter:
    """`fmrc plot FILE -o OUT [-t N]`: accepts(path, data) says whether the file is the domain's
    (`data`: the parsed JSON, or None for a file that is not JSON); plot(path, output, trial)
    writes the PNG, prints what it wrote, returns the exit code."""

    accepts: Callable[[Path, Any], bool]
    plot: Callable[[str, str, int], int]


# `fmrc stat FILE -t N --rrd OUT` for a results file of a domain without a stat command of its own:
# record(path, trial, out) writes the rerun recording of trial N, prints its path, returns the exit code.
Replayer = Callable[[str, int, str], int]


@dataclass(frozen=True)
class Domain:
    """A problem domain.  `name` is its ``problem_domain`` in results files and trials
    configurations; `title` is the heading of its section in docs/protocol.md."""

    name: str
    title: str
    summary: str
    protocol: tuple[ProtocolEntry, ...]
    register_cli: RegisterCli
    requires: tuple[Requirement, ...] = ()
    scorer: Scorer | None = None
    stat: StatCommand | None = None
    plotter: Plotter | None = None
    replay: Replayer | None = None
    # results files that name no problem_domain (the 2016 reference wrote none) are this domain's
    untagged_results: bool = False

    def __post_init__(self) -> None:
        keys = [e.key for e in self.protocol]
        dup = {k for k in keys if keys.count(k) > 1}
        if dup:
            raise ValueError(f"domain {self.name}: keys listed twice in its protocol: {sorted(dup)}")

    def missing(self) -> list[Requirement]:
        """The requirements of its live commands that are not installed."""
        return [r for r in self.requires if not r.installed()]

    def unavailable_reason(self) -> str | None:
        """One line saying what to install, or None when everything is there."""
        missing = self.missing()
        if not missing:
            return None
        packages = ", ".join(r.package for r in missing)
        commands = " and ".join(dict.fromkeys(r.install_command for r in missing))
        return f"needs {packages}, which is not installed: {commands}"


def protocol_table(protocol: Sequence[ProtocolEntry]) -> str:
    """The Markdown table of a protocol that heads its domain's section of docs/protocol.md."""
    lines = ["| key | kind | senders → receivers | message |", "|---|---|---|---|"]
    for e in protocol:
        message = e.message.__name__ + (f" → {e.reply.__name__}" if e.reply is not None else "")
        lines.append(f"| `{e.key}` | {e.kind} | {e.direction.replace('->', '→')} | {message} |")
    return "\n".join(lines) + "\n"
