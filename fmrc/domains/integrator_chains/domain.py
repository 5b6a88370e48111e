"""The integrator-chains domain as `fmrc` sees it (see fmrc/domains/spec.py)."""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import Any

from ..registry import problem_domain
from ..spec import Domain, Plotter, Scorer, StatCommand
from .protocol import PROTOCOL

NAME = "integrator_chains"


def _register_cli(commands: dict, bus_args) -> None:
    from .app import register_cli

    register_cli(commands, bus_args)


def _score_files(specs, rules=None):
    from .score import score_files

    return score_files(specs, rules)


def _render(report, trials: bool = False) -> str:
    from .score import render_table

    return render_table(report, trials=trials)


def _report_json(report) -> bytes:
    from .score import report_json

    return report_json(report)


def _stat_arguments(p: argparse.ArgumentParser) -> None:
    from .stat import add_arguments

    add_arguments(p)


def _stat(args: argparse.Namespace) -> int:
    from .stat import run

    return run(args)


def _plots(path: Path, data: Any) -> bool:
    return isinstance(data, dict) and "trials" in data and problem_domain(data) == NAME


def _plot(path: str, output: str, trial: int) -> int:
    """A results file's trial: `fmrc stat FILE -t N --traj -o OUT`."""
    from .stat import run

    ns = argparse.Namespace(file=path, trial=trial, traj=True, output=output, per_trial=False, instance=False,
                            word=False, wordmodrep=False, checksat=False, state="", input="", time=False, rrd=None)
    return run(ns)


DOMAIN = Domain(
    name=NAME,
    title="Integrator chains",
    summary="scaling chains of integrators (runner: dynamaestro)",
    protocol=PROTOCOL,
    register_cli=_register_cli,
    scorer=Scorer(_score_files, _render, _report_json),
    stat=StatCommand("inspect an integrator-chains results file (tdstat's options), check it exactly, plot it, "
                     "record a rerun replay", _stat_arguments, _stat),
    plotter=Plotter(_plots, _plot),
    untagged_results=True,
)
