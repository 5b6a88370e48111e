"""The cart-clearing domain as `fmrc` sees it (see fmrc/domains/spec.py)."""

from __future__ import annotations

from pathlib import Path
from typing import Any

from ..spec import Domain, Plotter, Requirement, Scorer
from .protocol import PROTOCOL

NAME = "cart_clearing"


def _register_cli(commands: dict, bus_args) -> None:
    from .app import register_cli

    register_cli(commands, bus_args)


def _score_files(specs, rules=None):
    from .score import score_files

    return score_files(specs, rules)


def _render(report, trials: bool = False) -> str:
    from .score import render_report

    return render_report(report, trials=trials)


def _report_json(report) -> bytes:
    from .score import report_json

    return report_json(report)


def _plots(path: Path, data: Any) -> bool:
    """Instances, instances files and results files of this domain."""
    if not isinstance(data, dict):
        return False
    if data.get("problem_domain") == NAME or (data.get("trialconf") or {}).get("problem_domain") == NAME:
        return True
    return {"cart", "bins"} <= data.keys() and "carts" in data


def _plot(path: str, output: str, trial: int) -> int:
    from .plot import plot_file

    out = plot_file(path, output, trial)
    print(f"wrote {out}")
    return 0


DOMAIN = Domain(
    name=NAME,
    title="Cart clearing",
    summary="factory cart clearing: an arm sorts the objects of carts into bins (runner: cart_clearing_runner)",
    protocol=PROTOCOL,
    register_cli=_register_cli,
    requires=(Requirement("pybullet", "pybullet", "sim"), Requirement("fcl", "python-fcl", "sim")),
    scorer=Scorer(_score_files, _render, _report_json),
    plotter=Plotter(_plots, _plot),
)
