"""The Dubins-traffic domain as `fmrc` sees it (see fmrc/domains/spec.py)."""

from __future__ import annotations

from pathlib import Path
from typing import Any

from ..registry import problem_domain
from ..spec import Domain, Plotter, Requirement, Scorer
from .protocol import PROTOCOL

NAME = "dubins_traffic"


def _register_cli(commands: dict, bus_args) -> None:
    from .app import register_cli

    register_cli(commands, bus_args)


def _score_files(specs, rules=None):
    from .app import score_files

    return score_files(specs, rules)


def _render(report, trials: bool = False) -> str:
    from .app import render_score

    return render_score(report, trials=trials)


def _report_json(report) -> bytes:
    from .app import report_json

    return report_json(report)


def _plots(path: Path, data: Any) -> bool:
    """An RND (.rnd, or JSON), a problem instance, or a results file of this domain."""
    if path.suffix == ".rnd":
        return True
    return isinstance(data, dict) and ("trials" not in data or problem_domain(data) == NAME)


def _plot(path: str, output: str, trial: int) -> int:
    from .app import plot_file

    print(plot_file(path, output, trial))
    return 0


def _replay(path: str, trial: int, out: str) -> int:
    """`fmrc stat FILE -t N --rrd OUT` for a Dubins results file."""
    from .replay import record_results

    print(record_results(path, out, trial))
    return 0


DOMAIN = Domain(
    name=NAME,
    title="Dubins traffic",
    summary="traffic network of Dubins cars (runner: dubins_traffic_maestro)",
    protocol=PROTOCOL,
    register_cli=_register_cli,
    # collision checking in the maestro and the monitor; scoring and plotting need none of it
    requires=(Requirement("fcl", "python-fcl", "sim"),),
    scorer=Scorer(_score_files, _render, _report_json),
    plotter=Plotter(_plots, _plot),
    replay=_replay,
)
