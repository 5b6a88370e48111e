"""The Dubins-traffic domain as `fmrc` sees it (see fmrc/domains/spec.py)."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

from ..registry import problem_domain
from ..spec import Domain, Plotter, Requirement, Scorer
from .protocol import PROTOCOL

NAME = "dubins_traffic"


def _register_cli(commands: dict, bus_args) -> None:
    from .app import register_cli

    register_cli(commands, bus_args)


def plot_file(path: str | Path, out: str | Path) -> Path:
    """PNG of an RND (.json / .rnd), a problem instance, or the first trial of a results file."""
    from .plot import plot_path

    return plot_path(path, out)


def score_files(paths: list[str | Path], rules: str | Path | dict | None = None) -> dict:
    """Scores of results files (``TEAM/CONTROLLER=PATH`` labels are accepted and the label kept):
    per trial, totals, and curves over #e-agents and road size."""
    from ...results import load
    from .score import score_results

    if rules is not None and not isinstance(rules, dict):
        try:
            rules = json.loads(Path(rules).read_text())
        except (OSError, json.JSONDecodeError) as exc:
            raise ValueError(f"cannot read scoring rules {rules}: {exc}") from None
    files = [str(p).split("=", 1)[1] if "=" in str(p) and not Path(p).exists() else p for p in paths]
    return score_results([load(p) for p in files], rules)


def render_score(report: dict, trials: bool = False) -> str:
    from .score import render_report

    return render_report(report, trials=trials)


def report_json(report: dict) -> bytes:
    return json.dumps(report, indent=2).encode()


def _plots(path: Path, data: Any) -> bool:
    """An RND (.rnd, or JSON), a problem instance, or a results file of this domain."""
    if path.suffix == ".rnd":
        return True
    return isinstance(data, dict) and ("trials" not in data or problem_domain(data) == NAME)


def _plot(path: str, output: str, trial: int) -> int:
    print(plot_file(path, output))
    return 0


DOMAIN = Domain(
    name=NAME,
    title="Dubins traffic",
    summary="traffic network of Dubins cars (runner: dubins_traffic_maestro)",
    protocol=PROTOCOL,
    register_cli=_register_cli,
    # collision checking in the maestro and the monitor; scoring and plotting need none of it
    requires=(Requirement("fcl", "python-fcl", "sim"),),
    scorer=Scorer(score_files, render_score, report_json),
    plotter=Plotter(_plots, _plot),
)
