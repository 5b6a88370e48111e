"""Integrator chains in the report: the scorer's outcomes, `fmrc stat --traj/--time`'s pictures with
the checker's violations marked, `fmrc stat --rrd`'s recording, decision time against n·m."""

from __future__ import annotations

import json
from dataclasses import dataclass
from itertools import combinations
from pathlib import Path
from typing import Any

import msgspec

from .build import STATE_DIR, Job, code_hash, digest, write_bytes
from .site import Controller, copy_job, json_job, page_job

DOMAIN = "integrator_chains"
TITLE = "Integrator chains"
# what an output's code is, in its key: scores and pictures do not depend on the pages' templates
CODE = ("report.ic", "report.marks", "report.curves", "domains.integrator_chains", "results")
MAX_VIEWS = 10  # 3-D subspaces drawn per trial; beyond, the axes in consecutive triples

EXPLAIN = {  # what each outcome category means; categories the scorer adds later show without one
    "skipped": "no decision was made",
    "correct_unrealizable": "declared unrealizable; the oracle proves it unrealizable",
    "incorrect_unrealizable": "declared unrealizable; the oracle proves it realizable (a wrong answer)",
    "unknown_realizability": "declared unrealizable; the oracle cannot decide the instance",
    "satisfied": "declared realizable; the exact checker finds the specification satisfied",
    "violated": "declared realizable; the exact checker found violations",
}


def _score(site: Path, specs: list[str], rules: str | None, out: str) -> str:
    """The scorer's outcomes and `fmrc run`'s table rows (which label every sample: slow on long
    trials, so cached with the scores, not recomputed by every build)."""
    from ..domains.integrator_chains.score import parse_label, score_files
    from ..domains.integrator_chains.summary import trial_row
    from ..results import load

    rows = [[trial_row(k, t) for k, t in enumerate(load(parse_label(spec)[2])["trials"])] for spec in specs]
    write_bytes(site / out, msgspec.json.encode({"outcomes": score_files(specs, rules).trials, "rows": rows}))
    return out


def check_rules(rules: Path | None) -> None:
    from ..domains.integrator_chains.score import load_rules

    load_rules(rules)


def score_job(c: Controller, rules: Path | None) -> Job:
    out = f"{STATE_DIR}/scores/{c.dir}.json"
    # the paths too: the outcomes name their source file
    key = digest(code_hash(*CODE), c.team, c.controller, [(str(f.path), f.sha) for f in c.files],
                 rules.read_bytes() if rules else None)
    return Job([out], key, _score, ([c.label_spec(f) for f in c.files], str(rules) if rules else None, out),
               label=f"score {c.team}/{c.controller}")


@dataclass
class View:
    site: Path
    controllers: list[Controller]
    outcomes: dict[str, list]  # controller dir -> its TrialOutcomes (files in order)
    rows: dict[str, list[list[dict]]]  # controller dir -> per file, per trial: summary.trial_row
    rules: dict
    rules_path: Path | None
    trials: list  # every TrialOutcome, in command-line order


def assemble(site: Path, controllers: list[Controller], rules_path: Path | None) -> View:
    from ..domains.integrator_chains.score import TrialOutcome, load_rules

    outcomes, rows, trials = {}, {}, []
    for c in controllers:
        cached = msgspec.json.decode((site / f"{STATE_DIR}/scores/{c.dir}.json").read_bytes())
        outcomes[c.dir] = msgspec.convert(cached["outcomes"], list[TrialOutcome])
        rows[c.dir] = cached["rows"]
    # `fmrc score` order: the files as given; a controller's trials stay in its files' order
    order = sorted(controllers, key=lambda c: c.files[0].position)
    for c in order:
        trials += outcomes[c.dir]
    return View(site, controllers, outcomes, rows, load_rules(rules_path), rules_path, trials)


def _file_trials(view: View, c: Controller):
    """(file index, results file, trial index, trial record, outcome) of every scored trial."""
    by_source: dict[tuple[str, int], Any] = {(o.source, o.index): o for o in view.outcomes[c.dir]}
    for j, f in enumerate(c.files):
        for k, trial in enumerate(f.data["trials"]):
            yield j, f, k, trial, by_source.get((str(f.path), k))


def _subspaces(n: int) -> list[tuple[int, ...]]:
    dims = min(3, n)
    subs = list(combinations(range(n), dims))
    if len(subs) <= MAX_VIEWS:
        return subs
    return [tuple((i + d) % n for d in range(3)) for i in range(0, n, 3)]


def _views(c: Controller, j: int, k: int, n: int) -> list[str]:
    stem = f"{c.dir}/{c.trial_stem(j, k)}"
    return [f"{stem}-y{'-'.join(map(str, s))}.png" for s in _subspaces(n)] + [f"{stem}-time.png"]


def _draw(site: Path, trial: dict, violations: list[dict], outs: list[str]) -> list[str]:
    import numpy as np

    from ..domains.integrator_chains.instance import ProblemInstance
    from ..domains.integrator_chains.plot import timeseries_figure, trajectory_figures
    from .marks import ChainsMarks, before_save

    inst = ProblemInstance.from_json(trial["problem_instance"])
    rows = np.asarray(trial["trajectory"], dtype=float)
    marks = ChainsMarks(trial, inst.n, inst.Xinit.tolist(), violations)
    with before_save(marks):
        for sub, out in zip(_subspaces(inst.n), outs):
            (site / out).parent.mkdir(parents=True, exist_ok=True)
            trajectory_figures(inst, rows, site / out, list(sub))
        # `fmrc stat --time`'s default view: every output axis and every input
        timeseries_figure(inst, rows, site / outs[-1], list(range(inst.n)), list(range(inst.n)))
    return outs


def _record(site: Path, trial: dict, violations: list[dict], out: str) -> str:
    from ..domains.integrator_chains.instance import ProblemInstance
    from ..domains.integrator_chains.replay import write_recording

    (site / out).parent.mkdir(parents=True, exist_ok=True)
    # as `fmrc stat --rrd` does: the checker's violations and the runner's own records
    write_recording(ProblemInstance.from_json(trial["problem_instance"]), trial, site / out,
                    violations=violations + (trial.get("violations") or []))
    return out


def _curve(site: Path, series: dict[str, list[list[float]]], out: str) -> str:
    from .curves import decision_time_curve

    decision_time_curve(series, site / out)
    return out


def asset_jobs(view: View) -> list[Job]:
    jobs = []
    code = code_hash(*CODE)
    series: dict[str, list[list[float]]] = {}
    for c in view.controllers:
        for f in c.files:
            jobs.append(copy_job(f.path, f.sha, f.copy))
        for j, f, k, trial, o in _file_trials(view, c):
            if o is not None and o.decision_time is not None:
                series.setdefault(f"{c.team}/{c.controller}", []).append([o.n * o.m, o.decision_time])
            if not trial.get("trajectory") or o is None:
                continue
            key = digest(code, f.trial_sha[k], o.violations)
            n = o.n
            jobs.append(Job(_views(c, j, k, n), digest("views", key), _draw, (trial, o.violations, _views(c, j, k, n)),
                            label=f"pictures {c.trial_page(j, k)}"))
            rrd = f"{c.dir}/{c.trial_stem(j, k)}.rrd"
            jobs.append(Job([rrd], digest("rrd", key), _record, (trial, o.violations, rrd), label=f"replay {rrd}"))
    if series:
        jobs.append(Job([f"{DOMAIN}/decision-time.svg"], digest(code, series), _curve,
                        (series, f"{DOMAIN}/decision-time.svg"), label="curve"))
    jobs += rules_jobs(view)
    return jobs


def rules_jobs(view: View) -> list[Job]:
    jobs = [json_job(view.rules, f"rules/{DOMAIN}-effective.json")]
    if view.rules_path is not None:
        jobs.append(copy_job(view.rules_path, digest(view.rules_path.read_bytes()),
                             f"rules/{DOMAIN}-{view.rules_path.name}"))
    return jobs


def _outcome(o) -> dict | None:
    """A TrialOutcome for a page, without the input's local path (the page names the file)."""
    if o is None:
        return None
    out = msgspec.to_builtins(o)
    out.pop("source", None)
    return out


def _seconds(pair) -> float:
    return pair[0] + pair[1] * 1e-9


def _trial_context(view: View, c: Controller, j: int, f, k: int, trial: dict, o, failed: dict) -> dict:
    from ..domains.integrator_chains.instance import ProblemInstance
    from ..domains.integrator_chains.spec import spec_of
    inst = ProblemInstance.from_json(trial["problem_instance"])
    start = _seconds(trial["start_time"])
    row = view.rows[c.dir][j][k]
    violations = [{"kind": v.get("kind"), "from": _seconds(v["time"]) - start if isinstance(v.get("time"), list) else None,
                   "to": _seconds(v["end"]) - start if isinstance(v.get("end"), list) else None,
                   "region": v.get("region"), "value": v.get("value"), "count": v.get("count", 1)}
                  for v in (o.violations if o else [])]
    pictures, note = [], ""
    stem = c.trial_stem(j, k)
    if not trial.get("trajectory"):
        note = ("no trajectory: declared unrealizable" if trial.get("realizable") is False
                else "no trajectory: no decision was made")
    elif o is None:
        note = "the scorer left this trial out"
    elif o is not None:
        views = _views(c, j, k, inst.n)
        if views[0] in failed:
            note = f"pictures could not be drawn: {failed[views[0]].splitlines()[0]}"
        else:
            pictures = [v.rsplit("/", 1)[1] for v in views]
    rrd = f"{c.dir}/{stem}.rrd"
    spec = spec_of(inst)
    n_trials = len(f.data["trials"])
    return {
        "title": f"{c.team}/{c.controller}: trial {k}", "domain": DOMAIN, "domain_title": TITLE,
        "team": c.team, "controller": c.controller, "file": f.path.name, "results_href": f.copy.rsplit("/", 1)[1],
        "index": k, "outcome": _outcome(o),
        "explain": EXPLAIN.get(o.category, "") if o is not None else "",
        "row": row, "violations": violations,
        "runner_violations": trial.get("violations") or [], "violation_counts": trial.get("violation_counts") or {},
        "rejected_counts": trial.get("rejected_input_counts") or {},
        "step_budget_expired": trial.get("step_budget_expired"),
        "pictures": pictures, "note": note,
        "rrd": f"{stem}.rrd" if trial.get("trajectory") and o is not None and rrd not in failed else None,
        "rrd_path": rrd,
        "instance": {"n": inst.n, "m": inst.m, "period": inst.period, "duration": trial.get("duration"),
                     "Xinit": [float(x) for x in inst.Xinit], "goals": [g.label for g in inst.goals],
                     "obstacles": [r.label for r in inst.obstacles], "form": spec.form,
                     "deadlines": dict(spec.deadlines)},
        "instance_json": json.dumps(trial["problem_instance"], indent=1),
        "prev": f"{c.trial_stem(j, k - 1)}.html" if k > 0 else None,
        "next": f"{c.trial_stem(j, k + 1)}.html" if k + 1 < n_trials else None,
    }


def page_jobs(view: View, failed: dict) -> tuple[list[Job], dict]:
    from ..domains.integrator_chains.score import build_report

    jobs = []
    for c in view.controllers:
        rows = []
        for j, f, k, trial, o in _file_trials(view, c):
            page = c.trial_page(j, k)
            jobs.append(page_job("ic_trial.html", _trial_context(view, c, j, f, k, trial, o, failed), page))
            rows.append({"href": page.rsplit("/", 1)[1], "file": f.path.name, "index": k,
                         "outcome": _outcome(o),
                         "end": trial.get("end_reason", "")})
        mine = [o for o in view.outcomes[c.dir]]
        jobs.append(page_job("ic_controller.html", {
            "title": f"{c.team}/{c.controller}", "domain": DOMAIN, "domain_title": TITLE, "team": c.team,
            "controller": c.controller, "rows": rows,
            "files": [{"name": f.path.name, "results_href": f.copy.rsplit("/", 1)[1], "date": f.data.get("date"),
                       "seed": f.data.get("seed"), "clock": f.data.get("clock")} for f in c.files],
            "total_2016": sum(o.score_2016 for o in mine), "total_weighted": sum(o.score_weighted for o in mine),
        }, c.page))
    # the scorer's own leaderboard under each rule: a team scores its best controller
    primary = build_report(view.trials, view.rules)
    boards = {}
    for rule in ("organisers_2016", "weighted"):
        teams = build_report(view.trials, {**view.rules, "primary": rule}).teams
        boards[rule] = [{"rank": i, "team": t.team, "controller": t.best_controller, "score": t.score,
                         "href": _controller(view, t.team, t.best_controller).page} for i, t in enumerate(teams, 1)]
    categories = list(dict.fromkeys(k for r in primary.controllers for k in r.counts))
    section = {
        "domain": DOMAIN, "title": TITLE, "primary": primary.primary, "boards": boards, "categories": categories,
        "explain": {k: EXPLAIN.get(k, "") for k in categories},
        "controllers": [{"team": r.team, "controller": r.controller, "trials": r.trials, "counts": r.counts,
                         "score_2016": r.score_2016, "score_weighted": r.score_weighted,
                         "median_decision_time": r.median_decision_time,
                         "href": _controller(view, r.team, r.controller).page} for r in primary.controllers],
        "rules": view.rules, "rules_effective": f"rules/{DOMAIN}-effective.json",
        "rules_file": f"rules/{DOMAIN}-{view.rules_path.name}" if view.rules_path else None,
        "rules_name": view.rules_path.name if view.rules_path else None,
        "curves": [{"src": f"{DOMAIN}/decision-time.svg",
                    "alt": "decision time against n·m, every decided trial of every controller"}]
        if f"{DOMAIN}/decision-time.svg" not in failed and any(o.decision_time is not None for o in view.trials) else [],
    }
    return jobs, section


def _controller(view: View, team: str, controller: str) -> Controller:
    return next(c for c in view.controllers if (c.team, c.controller) == (team, controller))
