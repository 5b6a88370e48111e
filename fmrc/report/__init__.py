"""`fmrc report`: a static web site of a competition's results.

``fmrc report [TEAM/CONTROLLER=]RESULTS... [--rules FILE] -o DIR`` writes, for
every problem domain among the results files:

* ``index.html``: the leaderboard under the organisers' 2016 rule and under the
  weighted criteria side by side, how each is computed, links to the rules used
  (copied under ``rules/``), every controller's totals and the curves over
  problem size;
* ``<domain>/<team>--<controller>/index.html``: the controller's per-trial table,
  its results file(s) copied beside it;
* ``<domain>/<team>--<controller>/trial-K.html``: one trial's verdict, its
  pictures with violations/infractions marked, the typed violations, the
  instance, and its rerun recording (``trial-K.rrd``, ``rerun FILE`` to watch).

Plain HTML and CSS: no script, no server, no network.  Scores come from the
domains' scorers, pictures from their plotting and replay functions.  Work is
parallel and incremental (see `fmrc.report.build`): a rerun on the same files
writes nothing; the build's state lives in ``DIR/.fmrc-report/``.
"""

from __future__ import annotations

import argparse
import os
import sys
from pathlib import Path

from ..config import ConfigError


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("files", nargs="+", metavar="[TEAM/CONTROLLER=]RESULTS")
    p.add_argument("-o", "--output", required=True, metavar="DIR", help="directory of the site (made or updated)")
    p.add_argument("--rules", action="append", default=[], metavar="[DOMAIN=]FILE",
                   help="scoring rules (JSON), as for `fmrc score`; DOMAIN=FILE for one domain only (repeatable)")
    p.add_argument("-j", "--jobs", type=int, metavar="N",
                   help=f"worker processes (default and at most: the number of CPUs, {os.cpu_count()})")
    p.add_argument("--screenshot", metavar="PNG", help="also save a screenshot of the index (headless Chromium)")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from .site import build

    if args.jobs is not None and args.jobs < 1:
        raise ConfigError("--jobs must be at least 1")
    summary = build(args.files, Path(args.output), args.rules, args.jobs, progress=not args.quiet)
    for job, error in summary["failed"].items():
        print(f"fmrc report: {job}: {error.splitlines()[0]}", file=sys.stderr)
    print(f"{summary['index']}: {summary['written']} files written, {len(summary['removed'])} removed, "
          f"{len(summary['failed'])} failed ({summary['up_to_date']} jobs up to date)")
    if args.screenshot:
        from .browser import screenshot

        print(screenshot(summary["index"], args.screenshot))
    return 1 if summary["failed"] else 0
