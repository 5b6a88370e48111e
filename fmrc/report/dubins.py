"""Dubins traffic in the report: the scorer's criteria and totals, `fmrc plot`'s picture with the
monitor's infractions marked, the trial's rerun recording, scores against e-agents and road size."""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

from .build import STATE_DIR, Job, code_hash, digest, write_bytes
from .site import Controller, copy_job, json_job, page_job

DOMAIN = "dubins_traffic"
TITLE = "Dubins traffic"
# what an output's code is, in its key: scores and pictures do not depend on the pages' templates
CODE = ("report.dubins", "report.marks", "report.curves", "domains.dubins_traffic", "results")


def _score(site: Path, paths: list[str], rules: str | None, out: str) -> str:
    from ..domains.dubins_traffic.app import score_files
    from ..domains.dubins_traffic.score import monitor_summary, score_trial
    from ..results import load

    report = score_files(paths, rules)  # what `fmrc score` says of these files together
    effective = {"weights": report["weights"]}
    per_file = []
    for p in paths:
        trials = []
        for record in load(p)["trials"]:
            criteria = score_trial(record, effective)
            infractions = monitor_summary(record)["infractions"] if criteria["started"] else []
            trials.append({"criteria": criteria, "infractions": infractions})
        per_file.append(trials)
    write_bytes(site / out, json.dumps({"report": report, "files": per_file}).encode())
    return out


def check_rules(rules: Path | None) -> None:
    """Refuse a bad rules file before any work starts (the scorer's own check)."""
    from ..domains.dubins_traffic.score import load_rules

    if rules is not None:
        load_rules(rules)


def score_job(c: Controller, rules: Path | None) -> Job:
    out = f"{STATE_DIR}/scores/{c.dir}.json"
    key = digest(code_hash(*CODE), [f.sha for f in c.files], rules.read_bytes() if rules else None)
    return Job([out], key, _score, ([str(f.path) for f in c.files], str(rules) if rules else None, out),
               label=f"score {c.team}/{c.controller}")


@dataclass
class View:
    site: Path
    controllers: list[Controller]
    scores: dict[str, dict]  # controller dir -> {"report", "files"}
    rules_path: Path | None


def assemble(site: Path, controllers: list[Controller], rules_path: Path | None) -> View:
    scores = {c.dir: json.loads((site / f"{STATE_DIR}/scores/{c.dir}.json").read_text()) for c in controllers}
    return View(site, controllers, scores, rules_path)


def _draw(site: Path, trial: dict, infractions: list[dict], title: str, out: str) -> str:
    from ..domains.dubins_traffic.instance import ProblemInstance
    from ..domains.dubins_traffic.plot import plot_network
    from .marks import TrafficMarks, before_save

    inst = ProblemInstance.from_dict(trial["problem_instance"])
    with before_save(TrafficMarks(trial, infractions)):
        plot_network(inst.rnd, site / out, inst, trial, title=title)
    return out


def _record(site: Path, trial: dict, out: str) -> str:
    from ..domains.dubins_traffic.replay import record_trial

    record_trial(trial, site / out)
    return out


def _curves(site: Path, series: dict, outs: list[str]) -> list[str]:
    from .curves import traffic_curves

    traffic_curves(series, site / outs[0], site / outs[1])
    return outs


CURVES = [f"{DOMAIN}/score-by-e-agents.svg", f"{DOMAIN}/score-by-road-size.svg"]


def asset_jobs(view: View) -> list[Job]:
    code = code_hash(*CODE)
    jobs = []
    series = {}
    for c in view.controllers:
        report = view.scores[c.dir]["report"]
        series[f"{c.team}/{c.controller}"] = report["curves"]
        for j, f in enumerate(c.files):
            jobs.append(copy_job(f.path, f.sha, f.copy))
            for k, trial in enumerate(f.data["trials"]):
                scored = view.scores[c.dir]["files"][j][k]
                stem = f"{c.dir}/{c.trial_stem(j, k)}"
                title = f.path.name  # as `fmrc plot FILE` titles it: the same picture for the same trial
                jobs.append(Job([f"{stem}.png"], digest(code, f.trial_sha[k], scored["infractions"], title), _draw,
                                (trial, scored["infractions"], title, f"{stem}.png"), label=f"picture {stem}"))
                if scored["criteria"]["started"] and trial.get("trajectory"):
                    jobs.append(Job([f"{stem}.rrd"], digest(code, f.trial_sha[k]), _record, (trial, f"{stem}.rrd"),
                                    label=f"replay {stem}"))
    if any(s["e_agents"] for s in series.values()):
        jobs.append(Job(list(CURVES), digest(code, series), _curves, (series, CURVES), label="curves"))
    weights = next(iter(view.scores.values()))["report"]["weights"] if view.scores else {}
    jobs.append(json_job({"weights": weights}, f"rules/{DOMAIN}-effective.json"))
    if view.rules_path is not None:
        jobs.append(copy_job(view.rules_path, digest(view.rules_path.read_bytes()),
                             f"rules/{DOMAIN}-{view.rules_path.name}"))
    return jobs


def _seconds(pair) -> float:
    return pair[0] + pair[1] * 1e-9


def _trial_context(c: Controller, j: int, f, k: int, trial: dict, scored: dict, failed: dict) -> dict:
    stem = c.trial_stem(j, k)
    start = _seconds(trial["start_time"]) if "start_time" in trial else 0.0
    infractions = [{"time": f_["header"]["stamp"]["sec"] + f_["header"]["stamp"]["nanosec"] * 1e-9 - start,
                    "kind": f_["kind"], "cars": f_["cars"], "x": f_["position"]["x"], "y": f_["position"]["y"],
                    "detail": f_.get("detail", "")} for f_ in scored["infractions"]]
    inst = trial["problem_instance"]
    png, rrd = f"{c.dir}/{stem}.png", f"{c.dir}/{stem}.rrd"
    has_rrd = scored["criteria"]["started"] and bool(trial.get("trajectory")) and rrd not in failed
    n_trials = len(f.data["trials"])
    return {
        "title": f"{c.team}/{c.controller}: trial {k}", "domain": DOMAIN, "domain_title": TITLE,
        "team": c.team, "controller": c.controller, "file": f.path.name, "results_href": f.copy.rsplit("/", 1)[1],
        "index": k, "c": scored["criteria"], "infractions": infractions,
        "picture": None if png in failed else f"{stem}.png",
        "note": f"picture could not be drawn: {failed[png].splitlines()[0]}" if png in failed else "",
        "rrd": f"{stem}.rrd" if has_rrd else None, "rrd_path": rrd,
        "rejected_counts": trial.get("rejected_input_counts") or {},
        "violation_counts": trial.get("violation_counts") or {},
        "steps": trial.get("steps"), "cars": trial.get("cars") or [],
        "instance": {"shape": inst["rnd"]["shape"], "length": inst["rnd"].get("length"), "goals": inst["goals"],
                     "e_agents": [{"name": a.get("name"), "type": a.get("type"), "params": a.get("params")}
                                  for a in inst.get("e-agents") or []],
                     "duration": trial.get("duration"), "trial_seed": trial.get("trial_seed")},
        "instance_json": json.dumps(inst, indent=1),
        "prev": f"{c.trial_stem(j, k - 1)}.html" if k > 0 else None,
        "next": f"{c.trial_stem(j, k + 1)}.html" if k + 1 < n_trials else None,
    }


def page_jobs(view: View, failed: dict) -> tuple[list[Job], dict]:
    jobs, rows = [], []
    for c in view.controllers:
        trials = []
        for j, f in enumerate(c.files):
            for k, trial in enumerate(f.data["trials"]):
                scored = view.scores[c.dir]["files"][j][k]
                page = c.trial_page(j, k)
                jobs.append(page_job("dubins_trial.html", _trial_context(c, j, f, k, trial, scored, failed), page))
                trials.append({"href": page.rsplit("/", 1)[1], "file": f.path.name, "index": k,
                               "c": scored["criteria"], "infractions": len(scored["infractions"])})
        report = view.scores[c.dir]["report"]
        jobs.append(page_job("dubins_controller.html", {
            "title": f"{c.team}/{c.controller}", "domain": DOMAIN, "domain_title": TITLE, "team": c.team,
            "controller": c.controller, "trials": trials, "totals": report["totals"], "curves": report["curves"],
            "files": [{"name": f.path.name, "results_href": f.copy.rsplit("/", 1)[1], "date": f.data.get("date"),
                       "seed": f.data.get("seed"), "clock": f.data.get("clock")} for f in c.files],
        }, c.page))
        rows.append({"team": c.team, "controller": c.controller, "totals": report["totals"], "href": c.page})
    boards = {}
    for rule in ("score_2016", "score_weighted"):
        best: dict[str, dict] = {}  # a team scores its best controller, as in integrator chains
        for r in sorted(rows, key=lambda r: (-r["totals"][rule], r["team"], r["controller"])):
            best.setdefault(r["team"], r)
        boards[rule] = [{"rank": i, "team": r["team"], "controller": r["controller"], "score": r["totals"][rule],
                         "href": r["href"]} for i, r in enumerate(best.values(), 1)]
    weights = next(iter(view.scores.values()))["report"]["weights"] if view.scores else {}
    section = {
        "domain": DOMAIN, "title": TITLE, "boards": boards, "weights": weights,
        "controllers": sorted(rows, key=lambda r: (-r["totals"]["score_2016"], r["team"], r["controller"])),
        "rules_effective": f"rules/{DOMAIN}-effective.json",
        "rules_file": f"rules/{DOMAIN}-{view.rules_path.name}" if view.rules_path else None,
        "rules_name": view.rules_path.name if view.rules_path else None,
        "curves": [{"src": CURVES[0], "alt": "mean scores against the number of e-agents"},
                   {"src": CURVES[1], "alt": "mean scores against the road network's size"}]
        if CURVES[0] not in failed and any(r["totals"]["started"] for r in rows) else [],
    }
    return jobs, section
