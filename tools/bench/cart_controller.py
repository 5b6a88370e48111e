"""Benchmark: the reference cart-clearing controller over seeded trials covering every arrival
variant and partner strategy.  Targets (issue 12 item 12): zero clearance infractions, zero wrong
bins, >= 95 % of the carts counted.

Each trial is played in process, in lockstep, by the real parts without the bus: the runner core
(`CartCore`, the pybullet world), the reference controller's `Planner`, the partner
(`PartnerAgent`, what the partner node runs) and the clearance monitor (`MonitorCore`, what the
monitor node runs), with the messages the bus would carry handed over in the order lockstep
gives them (the monitor and the controller see the partner's cells of the previous period).
The records are scored by `score.py` (section 9.3) and written as a results file, so that
`fmrc score` and the replay read them too.

    PYTHONPATH=. python tools/bench/cart_controller.py [--trials 20] [--first 0] [--seed 1] [--results FILE]

Trial k (from --first) plays variant x strategy number k mod 12 with the generator's seed seed + k.
"""

from __future__ import annotations

import argparse
import itertools
import json
import sys
import time
from collections import Counter
from pathlib import Path

import msgspec

sys.path.insert(0, str(Path(__file__).resolve().parents[2]))

from fmrc.controllers.cart_clearing.reference import Planner  # noqa: E402
from fmrc.domains.cart_clearing import protocol as P  # noqa: E402
from fmrc.domains.cart_clearing.instance import TrialsConfig  # noqa: E402
from fmrc.domains.cart_clearing.messages import Float64MultiArray  # noqa: E402
from fmrc.domains.cart_clearing.monitor import MonitorCore  # noqa: E402
from fmrc.domains.cart_clearing.partner_node import PartnerAgent, partner_seed  # noqa: E402
from fmrc.domains.cart_clearing.runner import CartCore, Phase  # noqa: E402
from fmrc.domains.cart_clearing.score import score_trial  # noqa: E402
from fmrc.events import Publish, TrialDone  # noqa: E402
from fmrc.msgs import Mode  # noqa: E402
from fmrc.results import ResultsWriter  # noqa: E402

SERVICES = {"grasp": "grasp", "release": "release", "ready": "ready", "done": "done"}
START_NS = 1_700_000_000 * 1_000_000_000
ME = "reference"


def play(core: CartCore, log=print) -> list[dict]:
    """Play every trial of `core` with the reference controller; the records, monitor reports in."""
    records = []
    now = START_NS
    pending = list(core.begin(now))
    planner = monitor = agent = None
    occupancy = None
    priorities: dict[str, int] = {}
    geometry = inst_msg = None
    while pending or core.phase is not Phase.FINISHED:
        if not pending:
            if core.phase is Phase.RUNNING and core.ready_to_step:
                pending = list(core.step())
                continue
            if core.phase is Phase.READY and planner is not None:
                ok, events = core.handle_mode(Mode.START, now, ME)
                pending = list(events)
                continue
            raise RuntimeError(f"stuck in phase {core.phase}")
        ev = pending.pop(0)
        if isinstance(ev, TrialDone):
            record = ev.record
            record["monitor"] = msgspec.to_builtins(monitor.report(inst_msg.stamp)) if monitor else None
            records.append(record)
            if planner is not None:
                planner.close()
            planner = monitor = agent = occupancy = None
            continue
        if not isinstance(ev, Publish):
            continue
        name, msg = ev.name, ev.msg
        if name == P.INSTANCE:
            if not msg.problemjson:
                continue
            inst_msg = msg
            inst = core.trial.instance
            planner = Planner(inst.public())
            priorities = {}
        elif name == P.ARM_GEOMETRY:
            geometry = msg
            monitor = MonitorCore(core.trial.instance.public(), geometry)
            agent = (None if core.trial.instance.partner.strategy == "none"
                     else PartnerAgent(core.trial.instance.public(), partner_seed(inst_msg), geometry))
        elif name == P.OBJECTS:
            planner.perceive(msg)
            priorities.update({o.id: o.priority for o in msg.objects})
        elif name == P.STATUS:
            planner.status = msg
        elif name == P.BIN_SIGNAL:
            planner.signals[msg.object] = msg.bin
        elif name == P.SCENE:
            monitor.observe(msg, occupancy)
            if agent is not None:
                answer, take = agent.answer(msg, priorities)
                if take is not None:
                    core.handle_take(take, now, "cart_clearing_partner")
                pending += core.handle_occupancy(answer, now, "cart_clearing_partner")
                occupancy = answer
        elif name == P.JOINT_STATES:
            planner.occupancy = occupancy
            q = msg.position
            target, service = planner.act(q)
            if service is not None:
                reply, events = core.handle_trigger(SERVICES[service], now, ME)
                pending += events
                revised = planner.replied(service, reply, q)  # the SDK's answer_state does the same
                if revised is not None:
                    target = revised
            pending += core.handle_command(Float64MultiArray([float(v) for v in target]), now, ME)
    return records


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--trials", type=int, default=20)
    ap.add_argument("--first", type=int, default=0, help="start at this trial number (to split a run in parts)")
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--results", default=None, help="also write the records here (a results file)")
    ap.add_argument("--time-limit", type=float, nargs=2, default=None, metavar=("LO", "HI"))
    args = ap.parse_args()
    variants, strategies = ["on_ready", "on_done", "rate"], ["none", "random", "adversarial", "helpful"]
    combos = list(itertools.product(variants, strategies))
    records = []
    t0 = time.perf_counter()
    for k in range(args.first, args.first + args.trials):
        variant, strategy = combos[k % len(combos)]
        conf = {"number_trials": 1, "arrival_variants": [variant], "partner_strategies": [strategy]}
        if args.time_limit:
            conf["time_limit_bounds"] = args.time_limit
        core = CartCore(TrialsConfig.from_json(conf), args.seed + k, clock="lockstep")
        started = time.perf_counter()
        rec = play(core)[0]
        core.world.close()
        s = score_trial(rec)
        records.append(rec)
        print(f"trial {k:2d} {variant:8s} {strategy:11s}: carts {s['carts_counted']}/{s['carts_arrived']} arrived "
              f"({s['carts']} in all), infractions {s['infractions']}, wrong/dropped "
              f"{len(s['contract']['guarantees']['right_bin']['failures'])}, end {rec['end_reason']}, "
              f"{rec['steps']} steps in {time.perf_counter() - started:.1f} s", flush=True)
        for f in (rec.get("monitor") or {}).get("infractions") or []:
            at = f["header"]["stamp"]["sec"] + f["header"]["stamp"]["nanosec"] * 1e-9 - START_NS / 1e9
            print(f"      infraction at {at:.2f} s: {f['link']} {f['distance'] * 1000:.1f} mm from {f['obstacle']}",
                  flush=True)
        for c in s["cart_outcomes"]:
            if not c["counted"]:
                print(f"      {c['cart']}: {'; '.join(c['reasons'])}", flush=True)
    if args.results:
        w = ResultsWriter(args.results, {"problem_domain": "cart_clearing", "controller": ME}, overwrite=True)
        for r in records:
            w.append(r)
    scores = [score_trial(r) for r in records]
    carts = sum(s["carts"] for s in scores)
    arrived = sum(s["carts_arrived"] for s in scores)
    counted = sum(s["carts_counted"] for s in scores)
    infractions = sum(s["infractions"] or 0 for s in scores)
    wrong = sum(len(s["contract"]["guarantees"]["right_bin"]["failures"]) for s in scores)
    reasons = Counter(r.split(":")[0] for s in scores for c in s["cart_outcomes"] for r in c["reasons"])
    print(f"\n{len(records)} trials ({time.perf_counter() - t0:.0f} s): carts counted {counted}/{carts} "
          f"({100 * counted / max(1, carts):.1f} %; {arrived} arrived), clearance infractions {infractions}, "
          f"wrong bins or drops {wrong}")
    print("targets: infractions 0 -> " + ("met" if infractions == 0 else "NOT met") + "; wrong bins 0 -> "
          + ("met" if wrong == 0 else "NOT met") + "; carts >= 95 % -> "
          + ("met" if counted >= 0.95 * carts else "NOT met"))
    if reasons:
        print("reasons a cart did not count: " + json.dumps(dict(reasons)))
    return 0


if __name__ == "__main__":
    sys.exit(main())
