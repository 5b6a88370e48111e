"""Scoring integrator-chains results files: the organisers' 2016 rule and the seed's weighted criteria.

Every trial is first put in an outcome category, independent of the rules:

* ``skipped``: no decision (no ``decision_time``);
* ``correct_unrealizable`` / ``incorrect_unrealizable``: declared unrealizable and
  the oracle (``oracle.decide``) proves the instance unrealizable / realizable;
* ``unknown_realizability``: declared unrealizable, the oracle cannot tell;
* ``satisfied``: declared realizable and the exact checker finds the finite
  prefix satisfies the spec;
* ``violated``: declared realizable and the checker found violations; the
  reasons are violation groups (``obstacle``, ``outside_Y``,
  ``input_outside_U``, ``goal_never_reached``, ``deadline``);
* ``cut_short``: decided, but the trial was not played to its end (ended by a
  RESET, a stop, a lost controller, a RESTART with no later attempt: any
  ``end_reason`` but ``duration``, ``unrealizable``, ``no_decision`` or none);
  the reasons are the end reason and the violation groups of what was played;
* ``invalid``: the record is not one the runner could have written (the
  checker's integrity violations: malformed rows or fields, stamps that do not
  increase, states that are not the dynamics' successors; or more trials than
  the trials configuration's ``number_trials``, counted as the runner counts:
  a restarted attempt with no later attempt does not count, and scores as
  skipped or cut short); the reasons are their kinds.

Which records are trials.  The attempts of one trial number (records ended by
``end_reason: "restart"`` and the attempt that follows, same instance) are ONE
trial, scored once from its last attempt, all its times (decision time,
deadlines) counted from the first moment its instance was available (the
earliest ``first_start_time``/``start_time`` of its attempts); the earlier
attempts stay in the results file and in ``TrialOutcome.attempts``.  That last
attempt is what an honest controller could have played (look for as long,
decide, fly the same inputs), so restarting never raises a score.

A trial cut short after its decision scores as a violation (or as the wrong
answer or invalid record it also is): its liveness was never shown and the
rest of it could have failed, so no way of ending a trial early (a RESET when
ahead, a controller that quits before it collides, a stop) ever scores above
playing it on.  A trial cut short before its decision is ``skipped``.  An
organiser who wants a trial replayed uses RESTART (its last attempt is scored).

``answer_correct`` also records a "realizable" declaration on an instance the
oracle proves unrealizable (its trajectory is then violated as well).

(a) Organisers' final 2016 rule, per trial: 0 if skipped; −1 if invalid, cut
short, a violation in ``organisers_2016.violations`` (default, and always
included: hitting an obstacle, a goal never reached — the rule's literal
text) or a wrong realizability answer; otherwise
n·m / decision time (s, from the instance stamp to the first input, floored at
``min_decision_time``).  A declared-unrealizable trial the oracle cannot
decide scores ``unknown_unrealizable`` (default 0: no guessing).  A
controller's score is the sum over its trials; a team's is its best
controller's.

(b) The seed's weighted criteria (section 6.4), per trial:
  skipped → 0;  invalid → −max(wrong_answer, violation);  cut short → −violation;
  wrong realizability answer → −wrong_answer;
  violation (``weighted.violations`` must list every group but
  ``malformed``) → −violation;
  otherwise correct_answer + decision_time · size · τ / (τ + t)
            + cycle_time · τc / (τc + mean cycle time)   [criterion 5, weight 0 by default]
  with size = m^integrators_exponent · n^dims_exponent
              · max(1, #goals)^goals_exponent · (1 + #obstacles)^obstacles_exponent
  (criteria 4a, 4b; 4c, 4d were not used in 2016: exponents 0 by default).
Because wrong_answer and violation must be > 0, every reward is ≥ 0 and every
violation group is weighted, a wrong answer always scores below no answer, any
violation below not trying, and an invalid record at most as a wrong answer or
a violation, whatever the weights — the orderings of the seed.  Rules that
would break them (a non-positive penalty, a violation group left out of
``weighted.violations``, obstacle or goal_never_reached left out of
``organisers_2016.violations``) are refused.  ``malformed`` is accepted in the
lists for older rules files; malformed records are ``invalid`` in any case.

Rules file (JSON; every key optional, defaults and constraints in ``Rules``)::

    {"primary": "organisers_2016" | "weighted",
     "organisers_2016": {"violations": ["obstacle", "goal_never_reached"],
                         "min_decision_time": 0.001, "unknown_unrealizable": 0.0},
     "weighted": {"correct_answer": 1.0, "wrong_answer": 2.0, "violation": 1.0,
                  "decision_time": 1.0, "time_scale": 1.0,
                  "integrators_exponent": 1.0, "dims_exponent": 1.0,
                  "goals_exponent": 0.0, "obstacles_exponent": 0.0,
                  "cycle_time": 0.0, "cycle_time_scale": 10.0,
                  "violations": ["obstacle", "outside_Y", "input_outside_U",
                                 "goal_never_reached", "deadline", "malformed"],
                  "unknown_unrealizable": 0.0}}
"""

from __future__ import annotations

import io
import json
import math
import statistics
import typing
from collections.abc import Iterable, Mapping, Sequence
from pathlib import Path
from typing import Annotated, Any, Literal

import msgspec
from msgspec import Meta

from ...config import ConfigError, dump, load_as_dict
from . import checker as ck
from .instance import ProblemInstance, noise_of
from .oracle import Answer, Unrealizable, decide, is_realizable
from .robust import is_stochastic
from .spec import spec_of

DOMAIN = "integrator_chains"
CATEGORIES = ("skipped", "correct_unrealizable", "incorrect_unrealizable", "unknown_realizability",
              "satisfied", "violated", "cut_short", "invalid")
# end reasons of a trial played to its end (None: the reference's records carry none)
PLAYED_OUT = frozenset({None, "duration", "unrealizable", "no_decision"})
RESTART = "restart"
REQUIRED_2016 = frozenset({"obstacle", "goal_never_reached"})  # the 2016 rule's literal text
GROUPS = {
    ck.START_IN_OBSTACLE: "obstacle", ck.OBSTACLE: "obstacle",
    ck.START_OUTSIDE_Y: "outside_Y", ck.OUTSIDE_Y: "outside_Y",
    ck.INPUT_OUTSIDE_U: "input_outside_U", ck.GOAL_NEVER_REACHED: "goal_never_reached",
    ck.DEADLINE: "deadline", ck.MALFORMED: "malformed",
}
ALL_GROUPS = frozenset(GROUPS.values())
# groups a weighted rule must weight; "malformed" records are invalid whatever the rules say
VIOLATION_GROUPS = ALL_GROUPS - {"malformed"}

Group = Literal["obstacle", "outside_Y", "input_outside_U", "goal_never_reached", "deadline", "malformed"]
assert set(typing.get_args(Group)) == ALL_GROUPS
NonNegative = Annotated[float, Meta(ge=0)]
Positive = Annotated[float, Meta(gt=0)]


def _need(violations: list[str], need: frozenset[str], where: str) -> None:
    if not need <= set(violations):
        raise ConfigError(f"{where}.violations must include {sorted(need - set(violations))} (every violation "
                          "must cost, so that it never scores above a skipped trial)")


class Organisers2016Rules(msgspec.Struct, forbid_unknown_fields=True, kw_only=True):
    violations: Annotated[list[Group], Meta(description=(
        "violation groups that give -1; must include obstacle and goal_never_reached"))] = \
        msgspec.field(default_factory=lambda: ["obstacle", "goal_never_reached"])
    min_decision_time: Annotated[Positive, Meta(description="floor (s) of the decision time in n·m / t")] = 0.001
    unknown_unrealizable: Annotated[float, Meta(description=(
        "score of a declared unrealizable the oracle cannot decide"))] = 0.0

    def __post_init__(self) -> None:
        _need(self.violations, REQUIRED_2016, "organisers_2016")


class WeightedRules(msgspec.Struct, forbid_unknown_fields=True, kw_only=True):
    correct_answer: Annotated[NonNegative, Meta(description="reward of a correct, violation-free trial")] = 1.0
    wrong_answer: Annotated[Positive, Meta(description="penalty of a wrong realizability answer")] = 2.0
    violation: Annotated[Positive, Meta(description="penalty of a violation or a trial cut short")] = 1.0
    decision_time: Annotated[NonNegative, Meta(description="weight of decision_time · size · τ / (τ + t)")] = 1.0
    time_scale: Annotated[Positive, Meta(description="τ (s) of the decision-time reward")] = 1.0
    integrators_exponent: Annotated[float, Meta(description="size factor m^e")] = 1.0
    dims_exponent: Annotated[float, Meta(description="size factor n^e")] = 1.0
    goals_exponent: Annotated[float, Meta(description="size factor max(1, #goals)^e")] = 0.0
    obstacles_exponent: Annotated[float, Meta(description="size factor (1 + #obstacles)^e")] = 0.0
    cycle_time: Annotated[NonNegative, Meta(description="weight of cycle_time · τc / (τc + mean cycle time)")] = 0.0
    cycle_time_scale: Annotated[Positive, Meta(description="τc (s) of the cycle-time reward")] = 10.0
    violations: Annotated[list[Group], Meta(description="violation groups that cost; must include every group")] = \
        msgspec.field(default_factory=lambda: ["obstacle", "outside_Y", "input_outside_U", "goal_never_reached",
                                               "deadline", "malformed"])
    unknown_unrealizable: Annotated[float, Meta(description=(
        "score of an undecidable unrealizable; between -wrong_answer and correct_answer"))] = 0.0

    def __post_init__(self) -> None:
        _need(self.violations, VIOLATION_GROUPS, "weighted")
        if not -self.wrong_answer <= self.unknown_unrealizable <= self.correct_answer:
            raise ConfigError("weighted.unknown_unrealizable must lie between -wrong_answer and correct_answer")


class Rules(msgspec.Struct, forbid_unknown_fields=True, kw_only=True):
    """The rules file; every key optional (defaults here, the one place they live)."""

    version: Annotated[Literal[0], Meta(description="format version")] = 0
    primary: Annotated[Literal["organisers_2016", "weighted"], Meta(description="the score that ranks")] = \
        "organisers_2016"
    organisers_2016: Organisers2016Rules = msgspec.field(default_factory=Organisers2016Rules)
    weighted: WeightedRules = msgspec.field(default_factory=WeightedRules)


DEFAULT_RULES: dict[str, Any] = dump(Rules())


def load_rules(rules: str | Path | Mapping[str, Any] | None) -> dict[str, Any]:
    """The rules (a file or a dict; None: the defaults) checked by ``Rules``, as a dict."""
    return load_as_dict(rules, Rules, "rules")


# -- outcomes ----------------------------------------------------------------------------
class TrialOutcome(msgspec.Struct):
    team: str
    controller: str
    source: str
    index: int
    n: int
    m: int
    goals: int
    obstacles: int
    category: str
    reasons: list[str]  # violation groups (violated), or the oracle's reason / why
    declared: bool | None  # realizable? None: no answer
    truth: bool | None  # the oracle's: None = unknown
    answer_correct: bool | None
    decision_time: float | None
    score_2016: float
    score_weighted: float
    cycles: int = 0
    shortest_cycle: float | None = None
    longest_cycle: float | None = None
    violations: list[dict] = []
    attempts: list[int] = []  # results-file indices of every attempt of this trial (restarts), the scored last
    end_reason: str | None = None
    max_state_mismatch: float = 0.0
    noise: str | None = None  # "bounded" or "stochastic" when the instance has noise


class ControllerRow(msgspec.Struct):
    team: str
    controller: str
    trials: int
    counts: dict[str, int]
    score_2016: float
    score_weighted: float
    median_decision_time: float | None
    decision_time_by_size: dict[str, float]  # "n=2,m=3" -> median decision time of correct answers
    # per noise kind ("bounded", "stochastic"): trials declared realizable, satisfied, rate, Wilson 95 % interval
    satisfaction_under_noise: dict[str, dict] = {}


def wilson_interval(successes: int, trials: int, z: float = 1.959964) -> tuple[float, float]:
    """The Wilson score interval of a binomial proportion (95 % by default); (0, 1) for no trials."""
    if trials <= 0:
        return 0.0, 1.0
    p = successes / trials
    denom = 1 + z * z / trials
    centre = (p + z * z / (2 * trials)) / denom
    half = z * math.sqrt(p * (1 - p) / trials + z * z / (4 * trials * trials)) / denom
    return max(0.0, centre - half), min(1.0, centre + half)


def satisfaction_rate(satisfied: int, attempted: int) -> dict:
    lo, hi = wilson_interval(satisfied, attempted)
    return {"attempted": attempted, "satisfied": satisfied,
            "rate": satisfied / attempted if attempted else None, "wilson95": [lo, hi]}


def noise_kind(instance: ProblemInstance) -> str | None:
    noise = noise_of(instance)
    if noise is None:
        return None
    return "stochastic" if is_stochastic(noise) else "bounded"


class TeamRow(msgspec.Struct):
    team: str
    best_controller: str
    score: float  # under the primary rule


class Report(msgspec.Struct):
    domain: str
    primary: str
    rules: dict
    trials: list[TrialOutcome]
    controllers: list[ControllerRow]
    teams: list[TeamRow]


def classify(trial: Mapping[str, Any], answer: Answer | None = None,
             check: ck.TrialCheck | None = None,
             available_ns: int | None = None) -> tuple[str, list[str], bool | None, bool | None, ck.TrialCheck]:
    """(category, reasons, truth, answer_correct, check) of one results-file trial, as if played
    to its end (``score_trial`` applies the end reason); times from ``available_ns`` if given."""
    check = check or ck.check_trial(trial, available_ns=available_ns)
    if not check.answered:
        return "skipped", [], None, None, check
    inst = ProblemInstance.from_json(trial["problem_instance"])
    answer = answer or decide(inst, spec_of(inst))
    truth = is_realizable(answer)
    declared = bool(check.realizable)
    correct = None if truth is None else declared == truth
    if not check.valid:
        return "invalid", sorted(check.kinds() & ck.INTEGRITY_KINDS), truth, correct, check
    if not declared:
        if truth is None:
            return "unknown_realizability", [answer.why], truth, correct, check
        return ("correct_unrealizable" if truth is False else "incorrect_unrealizable"), \
            ([answer.reason.kind] if isinstance(answer, Unrealizable) else []), truth, correct, check
    groups = sorted({GROUPS.get(v.kind, v.kind) for v in check.violations})
    if groups or not check.satisfied:
        return "violated", groups or ["not_satisfied"], truth, correct, check
    return "satisfied", [], truth, correct, check


def score_trial(trial: Mapping[str, Any], rules: Mapping[str, Any], *, team: str = "", controller: str = "",
                source: str = "", index: int = 0, answer: Answer | None = None, available_ns: int | None = None,
                attempts: Sequence[int] = (), beyond_number_trials: bool = False) -> TrialOutcome:
    """One trial (its last attempt when restarted: ``available_ns`` is its instance's first start)."""
    category, reasons, truth, correct, check = classify(trial, answer, available_ns=available_ns)
    inst = ProblemInstance.from_json(trial["problem_instance"])
    n, m = inst.n, inst.m
    groups = {GROUPS.get(v.kind, v.kind) for v in check.violations}
    t = check.decision_time
    r16, rw = rules["organisers_2016"], rules["weighted"]
    end_reason = trial.get("end_reason")
    if beyond_number_trials:
        category, reasons = "invalid", ["beyond_number_trials"]
    elif check.answered and end_reason not in PLAYED_OUT and category != "invalid" and correct is not False:
        # not played to its end: scored as a violation, never above playing on (see the docstring)
        category, reasons = "cut_short", [str(end_reason)] + sorted(groups - {"goal_never_reached"})

    if category == "skipped":
        s16 = sw = 0.0
    elif category == "invalid":
        s16, sw = -1.0, -float(max(rw["wrong_answer"], rw["violation"]))
    elif category == "cut_short":
        s16, sw = -1.0, -float(rw["violation"])
    elif category == "unknown_realizability":
        s16, sw = float(r16["unknown_unrealizable"]), float(rw["unknown_unrealizable"])
    elif correct is False:
        s16, sw = -1.0, -float(rw["wrong_answer"])
    else:
        bad16 = category == "violated" and bool(groups & set(r16["violations"]))
        badw = category == "violated" and bool(groups & set(rw["violations"]))
        s16 = -1.0 if bad16 else n * m / max(t or 0.0, r16["min_decision_time"])
        if badw:
            sw = -float(rw["violation"])
        else:
            size = (m ** rw["integrators_exponent"] * n ** rw["dims_exponent"]
                    * max(1, len(inst.goals)) ** rw["goals_exponent"]
                    * (1 + len(inst.obstacles)) ** rw["obstacles_exponent"])
            tau = rw["time_scale"]
            sw = rw["correct_answer"] + rw["decision_time"] * size * tau / (tau + max(t or 0.0, 0.0))
            if rw["cycle_time"] > 0 and check.cycles.count:
                mean_cycle = check.cycles.ends[-1] / check.cycles.count
                tc = rw["cycle_time_scale"]
                sw += rw["cycle_time"] * tc / (tc + mean_cycle)
    return TrialOutcome(team, controller, source, index, n, m, len(inst.goals), len(inst.obstacles), category,
                        reasons, check.realizable if check.answered else None, truth, correct, t,
                        float(s16), float(sw), check.cycles.count, check.cycles.shortest, check.cycles.longest,
                        check.violations_json(), list(attempts) or [index], end_reason, check.max_state_mismatch,
                        noise_kind(inst))


# -- files, tables, leaderboard -------------------------------------------------------------
def parse_label(spec: str | Path) -> tuple[str | None, str | None, Path]:
    """``TEAM/CONTROLLER=PATH``, ``TEAM=PATH`` or a plain path."""
    text = str(spec)
    if "=" in text and not Path(text).exists():
        label, path = text.split("=", 1)
        team, _, controller = label.partition("/")
        return team or None, controller or None, Path(path)
    return None, None, Path(text)


def score_results(data: Mapping[str, Any], team: str, controller: str, rules: Mapping[str, Any] | None = None,
                  source: str = "", cache: dict[str, Answer] | None = None) -> list[TrialOutcome]:
    rules = load_rules(rules) if rules is None or "weighted" not in rules else rules
    domain = (data.get("trialconf") or {}).get("problem_domain", DOMAIN)
    if domain != DOMAIN:
        raise ValueError(f"{source or 'results'} is for problem domain {domain!r}, not {DOMAIN}")
    cache = {} if cache is None else cache
    records = data.get("trials") or []
    limit = (data.get("trialconf") or {}).get("number_trials")
    limit = limit if isinstance(limit, int) and not isinstance(limit, bool) and limit >= 0 else None
    out = []
    counted = 0  # as the runner counts toward number_trials: a lone restarted attempt does not count
    for attempts in trial_attempts(records):
        trial = records[attempts[-1]]
        beyond = limit is not None and counted >= limit and trial.get("end_reason") != RESTART
        counted += trial.get("end_reason") != RESTART
        key = json.dumps(trial.get("problem_instance"), sort_keys=True)
        if key not in cache:
            inst = ProblemInstance.from_json(trial["problem_instance"])
            cache[key] = decide(inst, spec_of(inst))
        out.append(score_trial(trial, rules, team=team, controller=controller, source=source, index=attempts[-1],
                               answer=cache[key], available_ns=first_available_ns(records[i] for i in attempts),
                               attempts=attempts, beyond_number_trials=beyond))
    return out


def trial_attempts(records: Sequence[Mapping[str, Any]]) -> list[list[int]]:
    """Indices of the records of each trial: a record ended by RESTART and the next record on
    the same instance (same ``instance_number`` when both carry one) are attempts of one trial."""
    groups: list[list[int]] = []
    for i, rec in enumerate(records):
        if groups and _continues(records[groups[-1][-1]], rec):
            groups[-1].append(i)
        else:
            groups.append([i])
    return groups


def _continues(prev: Mapping[str, Any], rec: Mapping[str, Any]) -> bool:
    if prev.get("end_reason") != RESTART or prev.get("problem_instance") != rec.get("problem_instance"):
        return False
    a, b = prev.get("instance_number"), rec.get("instance_number")
    return a is None or b is None or a == b


def first_available_ns(attempts: Iterable[Mapping[str, Any]]) -> int | None:
    """The first moment the instance was available: the earliest start of any attempt."""
    starts = [ck.stamp_ns(rec.get(key)) for rec in attempts for key in ("first_start_time", "start_time")]
    return min((v for v in starts if v is not None), default=None)


def score_files(paths: Sequence[str | Path], rules: str | Path | Mapping[str, Any] | None = None) -> Report:
    """Score results files, each labelled ``TEAM/CONTROLLER=PATH`` (or carrying top-level
    ``team``/``controller`` keys, else named after the file)."""
    rules = load_rules(rules)
    cache: dict[str, Answer] = {}
    trials: list[TrialOutcome] = []
    for spec in paths:
        team, controller, path = parse_label(spec)
        try:
            data = json.loads(path.read_text())
        except (OSError, json.JSONDecodeError) as exc:
            raise ValueError(f"cannot read results file {path}: {exc}") from None
        if not isinstance(data, dict) or not isinstance(data.get("trials"), list):
            raise ValueError(f"results file {path} has no list of trials")
        team = team or str(data.get("team") or path.stem)
        controller = controller or str(data.get("controller") or path.stem)
        trials += score_results(data, team, controller, rules, str(path), cache)
    return build_report(trials, rules)


def build_report(trials: list[TrialOutcome], rules: Mapping[str, Any]) -> Report:
    primary = rules["primary"]
    rows: list[ControllerRow] = []
    keys = list(dict.fromkeys((t.team, t.controller) for t in trials))
    for team, controller in keys:
        mine = [t for t in trials if (t.team, t.controller) == (team, controller)]
        counts = {c: sum(t.category == c for t in mine) for c in CATEGORIES}
        good = [t for t in mine if t.answer_correct and t.category in ("satisfied", "correct_unrealizable")]
        by_size: dict[str, list[float]] = {}
        for t in good:
            by_size.setdefault(f"n={t.n},m={t.m}", []).append(t.decision_time or 0.0)
        times = [t.decision_time for t in mine if t.decision_time is not None]
        noisy = {}
        for kind in ("bounded", "stochastic"):
            tried = [t for t in mine if t.noise == kind and t.declared]
            if tried:
                noisy[kind] = satisfaction_rate(sum(t.category == "satisfied" for t in tried), len(tried))
        rows.append(ControllerRow(team, controller, len(mine), counts,
                                  sum(t.score_2016 for t in mine), sum(t.score_weighted for t in mine),
                                  statistics.median(times) if times else None,
                                  {k: statistics.median(v) for k, v in sorted(by_size.items())}, noisy))
    key = (lambda r: r.score_2016) if primary == "organisers_2016" else (lambda r: r.score_weighted)
    rows.sort(key=lambda r: (-key(r), r.team, r.controller))
    teams: list[TeamRow] = []
    for row in rows:
        if all(t.team != row.team for t in teams):
            teams.append(TeamRow(row.team, row.controller, key(row)))
    return Report(DOMAIN, primary, dict(rules), trials, rows, teams)


def render_table(report: Report, trials: bool = False) -> str:
    """Plain-text tables: per controller, the leaderboard, and optionally every trial."""
    from rich import box
    from rich.console import Console
    from rich.table import Table

    buf = io.StringIO()
    console = Console(file=buf, width=140, color_system=None, force_terminal=False)
    ctab = Table(title=f"{report.domain}: controllers (primary rule: {report.primary})", box=box.ASCII)
    for col in ("team", "controller", "trials", "skip", "ok-unr", "bad-unr", "unk", "sat", "viol",
                "cut", "inval", "2016", "weighted", "median t_dec"):
        ctab.add_column(col, justify="left" if col in ("team", "controller") else "right")
    for r in report.controllers:
        c = r.counts
        ctab.add_row(r.team, r.controller, str(r.trials), str(c["skipped"]), str(c["correct_unrealizable"]),
                     str(c["incorrect_unrealizable"]), str(c["unknown_realizability"]), str(c["satisfied"]),
                     str(c["violated"]), str(c["cut_short"]), str(c["invalid"]),
                     f"{r.score_2016:.3f}", f"{r.score_weighted:.3f}",
                     "-" if r.median_decision_time is None else f"{r.median_decision_time:.4f}")
    console.print(ctab)
    for r in report.controllers:
        for kind, rate in r.satisfaction_under_noise.items():
            lo, hi = rate["wilson95"]
            console.print(f"{r.team}/{r.controller}, {kind} noise: {rate['satisfied']}/{rate['attempted']} attempted "
                          f"trials satisfied = {100 * rate['rate']:.1f} % (95 % Wilson interval "
                          f"{100 * lo:.1f}-{100 * hi:.1f} %)")
    ltab = Table(title="leaderboard (a team scores its best controller)", box=box.ASCII)
    for col in ("rank", "team", "best controller", "score"):
        ltab.add_column(col)
    for i, t in enumerate(report.teams, 1):
        ltab.add_row(str(i), t.team, t.best_controller, f"{t.score:.3f}")
    console.print(ltab)
    if trials:
        ttab = Table(title="trials", box=box.ASCII)
        for col in ("team/controller", "#", "n", "m", "category", "reasons", "t_dec", "2016", "weighted"):
            ttab.add_column(col)
        for t in report.trials:
            ttab.add_row(f"{t.team}/{t.controller}", str(t.index), str(t.n), str(t.m), t.category,
                         ", ".join(t.reasons), "-" if t.decision_time is None else f"{t.decision_time:.4f}",
                         f"{t.score_2016:.3f}", f"{t.score_weighted:.3f}")
        console.print(ttab)
    return buf.getvalue()


def report_json(report: Report) -> bytes:
    return msgspec.json.encode(report)
