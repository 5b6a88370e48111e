"""The LTL contract's text (SPIN syntax) and the checker's verdict on each clause over recorded trials."""

from __future__ import annotations

import re

from fmrc.domains.cart_clearing.checker import Timeline, cart_outcomes, check_trial
from fmrc.domains.cart_clearing.spec import contract, prop, to_formula

from .records import event, good_events, infraction, instance, record


def test_formula_lists_every_assumption_and_guarantee_in_spin_syntax():
    inst = instance()
    text = to_formula(inst)
    assert text.startswith("((") and ") -> ((" in text
    assumptions, guarantees = text.split(")) -> ((", 1)
    for r in range(3):
        for c in range(2):
            assert f"[]<> !lit_{r}_{c}" in assumptions
    for o in ("o1", "o2", "o3"):
        assert f"(([]<> grasp_{o}) -> (<> held_{o}))" in assumptions
        assert f"[] !wrong_{o} && [] !dropped_{o}" in guarantees
    assert "[] ((ready && more && !present) -> <> present)" in assumptions
    assert "[] clear" in guarantees
    # priority only within a cart and only from a lower level to a higher one
    assert "(!held_o2 W binned_o1)" in guarantees
    assert "held_o1 W" not in guarantees and "held_o3 W" not in guarantees
    assert "[] (present_cart_0 -> <> cleared_cart_0)" in guarantees
    # only SPIN's LTL operators and identifiers
    assert re.fullmatch(r"[A-Za-z0-9_ ()!&|<>\[\]\-W]+", text), text
    assert text.count("(") == text.count(")")


def test_no_partner_no_fairness_clause_and_variants_differ():
    kinds = {c.kind for c in contract(instance(partner="none")).assumptions}
    assert "partner_fairness" not in kinds
    on_done = [c.formula for c in contract(instance(variant="on_done")).assumptions if c.kind == "arrivals"]
    rate = [c.formula for c in contract(instance(variant="rate")).assumptions if c.kind == "arrivals"]
    assert on_done == ["[] (done -> <> !present) && [] ((!present && more) -> <> present)"]
    assert rate == ["[] (more -> <> arrives)"]
    assert prop("cart-1.b") == "cart_1_b"


def _verdicts(rec):
    out = check_trial(rec)
    return ({k: v["holds"] for k, v in out["assumptions"].items()},
            {k: v["holds"] for k, v in out["guarantees"].items()}, out)


def test_a_clean_trial_satisfies_every_clause():
    a, g, out = _verdicts(record())
    assert a == {"partner_fairness": True, "grasp_success": True, "arrivals": True}
    assert g == {"clearance": True, "priority": True, "right_bin": True, "cart_done": True}
    assert out["contract_holds"] is True
    assert all(c["counted"] for c in cart_outcomes(Timeline.of(record())))


def test_priority_order_broken():
    events = good_events()
    # o2 (level 1) picked at 4 s, before o1 (level 0) is binned at 5 s
    events[6] = event(4.0, "grasp", object="o2", success=True, attempt=1)
    events.sort(key=lambda e: e["time"])
    _, g, out = _verdicts(record(events))
    assert g["priority"] is False and "o2 (level 1) picked at 4.00s before o1" in out["guarantees"]["priority"]["failures"][0]
    assert out["contract_holds"] is False
    carts = cart_outcomes(Timeline.of(record(events)))
    assert not carts[0]["counted"] and "priority order broken: o2 before o1" in carts[0]["reasons"]
    assert carts[1]["counted"]


def test_wrong_bin_drop_and_unfinished_cart():
    events = good_events()
    events[8] = event(8.0, "release", object="o2", outcome="deposit", bin="bin_a", signalled="bin_b", correct=False)
    events[-1] = event(12.0, "release", object="o3", outcome="drop", bin=None, signalled="bin_b", correct=False)
    _, g, out = _verdicts(record(events))
    assert g["right_bin"] is False and g["cart_done"] is False
    failures = out["guarantees"]["right_bin"]["failures"]
    assert any("o2 released at 8.00s into a wrong bin" in f for f in failures)
    assert any("o3 dropped at 12.00s" in f for f in failures)
    assert out["guarantees"]["cart_done"]["failures"] == ["cart_0: o2 not in their bins by the end",
                                                          "cart_1: o3 not in their bins by the end"]


def test_clearance_infraction_spoils_the_cart_at_the_station_only():
    rec = record(infractions=[infraction(7.0)])
    _, g, out = _verdicts(rec)
    assert g["clearance"] is False and "link_6 11.0 mm from object:o2" in out["guarantees"]["clearance"]["failures"][0]
    carts = cart_outcomes(Timeline.of(rec))
    assert not carts[0]["counted"] and carts[0]["infractions"] == 1 and carts[1]["counted"]
    # without a monitor report the clearance guarantee is undecided, never passed
    _, g, out = _verdicts(record(monitor=False))
    assert g["clearance"] is None and out["contract_holds"] is None


def test_assumptions_broken_by_the_environment():
    # the partner keeps cell (1, 1) lit for 3 s (bound 2 s); the third attempt (K = 3) fails
    events = good_events() + [event(20.0, "occupancy", cells=[[1, 1]]), event(23.0, "occupancy", cells=[[0, 0]]),
                              event(24.0, "occupancy", cells=[])]
    events.insert(3, event(2.2, "grasp", object="o1", success=False, attempt=3, reason="failed"))
    a, g, out = _verdicts(record(events))
    assert a["partner_fairness"] is False and "cell 1,1 lit 3.00s" in out["assumptions"]["partner_fairness"]["failures"][0]
    assert a["grasp_success"] is False
    assert out["contract_holds"] is True  # the implication holds when the environment broke its part
    # a ready that no cart answers within travel_time breaks the on_ready arrival assumption
    events = [event(0.1, "ready", success=True)]
    a, _, _ = _verdicts(record(events))
    assert a["arrivals"] is False


def test_partner_takes_count_as_binned():
    events = [e for e in good_events() if e.get("object") != "o2"]
    events.insert(6, event(6.0, "partner_take", object="o2", accepted=True))
    rec = record(events)
    _, g, _ = _verdicts(rec)
    assert g["cart_done"] is True and g["priority"] is True
    carts = cart_outcomes(Timeline.of(rec))
    assert carts[0]["counted"] and carts[0]["by_partner"] == 1
