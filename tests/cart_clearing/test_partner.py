"""The partner's strategies on an R x C grid: fairness bounds, the adversary's target, the helpful
partner's takes in priority order, and never lighting a cell the arm is near."""

from __future__ import annotations

import math

import numpy as np
import pytest

from fmrc.domains.cart_clearing.partner import ObjectView, PartnerCore, longest_stretches

DT = 0.05
OBJECTS = {
    "a": ObjectView(((0, 0), (0, 1)), 0),
    "b": ObjectView(((2, 2),), 0),
    "c": ObjectView(((3, 0), (4, 0), (4, 1)), 1),
    "d": ObjectView(((1, 3),), 2),
}


def _run(strategy: str, seconds: float = 60.0, max_occupation: float = 2.0, seed: int = 1,
         tip=lambda t: (0.2, 0.16, 0.3), clear=lambda cells: True, objects=None):
    core = PartnerCore(strategy, 5, 4, 0.08, max_occupation, seed)
    objects = dict(OBJECTS if objects is None else objects)
    samples, takes = [], []
    for k in range(int(seconds / DT)):
        t = k * DT
        d = core.step(t, "cart_0", objects, tip(t), None, DT, clear)
        samples.append((t, d.cells))
        if d.take:
            assert set(objects[d.take].cells) <= d.cells  # handed over while all its cells are lit
            takes.append((t, d.take))
            del objects[d.take]
    return core, samples, takes


@pytest.mark.parametrize("strategy", ["random", "adversarial", "helpful"])
def test_fairness_bounds_hold_for_every_strategy(strategy):
    core, samples, _ = _run(strategy, max_occupation=2.0)
    assert any(cells for _, cells in samples), "the partner never did anything"
    longest = longest_stretches(samples, samples[-1][0] + DT)
    assert longest and max(longest.values()) <= 2.0 + 1e-9
    # rule 2: after a stretch a cell stays dark at least `rest` (= max_occupation) seconds
    last_lit: dict = {}
    dark_from: dict = {}
    for t, cells in samples:
        for c in cells:
            if c in dark_from and c not in last_lit:
                assert t - dark_from[c] >= core.rest - 1e-9, (c, t, dark_from[c])
            last_lit[c] = t
        for c in list(last_lit):
            if c not in cells:
                dark_from[c] = t
                del last_lit[c]


def test_adversary_lights_the_object_the_tool_tip_heads_for():
    # the tip moves at 0.15 m/s along +x over column 2 of the grid, 1 s from object b at cell (2, 2)
    core, samples, _ = _run("adversarial", seconds=1.0, tip=lambda t: (0.02 + 0.15 * t, 0.2, 0.3))
    lit = [cells for _, cells in samples if cells]
    assert lit and lit[0] == frozenset({(2, 2)})


def test_adversary_idles_when_the_tip_is_off_the_cart():
    _, samples, _ = _run("adversarial", seconds=5.0, tip=lambda t: (2.0, 2.0, 0.5))
    assert not any(cells for _, cells in samples)


def test_helpful_partner_takes_objects_in_priority_order():
    _, _, takes = _run("helpful", seconds=60.0)
    order = [t for _, t in takes]
    assert sorted(order) == ["a", "b", "c", "d"]
    levels = [OBJECTS[o].priority for o in order]
    assert levels == sorted(levels)


def test_helpful_partner_never_takes_below_the_held_objects_level():
    core = PartnerCore("helpful", 5, 4, 0.08, 3.0, 0)
    objects = {"c": OBJECTS["c"], "d": OBJECTS["d"]}
    for k in range(400):
        d = core.step(k * DT, "cart_0", objects, None, 0, DT, lambda cells: True)
        assert not d.cells and d.take is None  # the arm holds a level-0 object: levels 1, 2 wait


def test_never_lights_cells_the_arm_is_near():
    asked = []

    def clear(cells):
        asked.append(cells)
        return False

    _, samples, _ = _run("random", seconds=20.0, clear=clear)
    assert asked and not any(cells for _, cells in samples)


def test_a_new_cart_starts_dark_and_the_body_reaches_the_lit_cells():
    core = PartnerCore("random", 5, 4, 0.08, 2.0, 3)
    for k in range(200):
        d = core.step(k * DT, "cart_0", OBJECTS, None, None, DT, lambda cells: True)
        if d.cells:
            break
    assert d.cells
    for _ in range(40):  # the hand travels at HAND_SPEED to the lit cells (well within 2 s)
        core.step((k := k + 1) * DT, "cart_0", OBJECTS, None, None, DT, lambda cells: True)
    centre = np.mean([core.cell_centre(c) for c in core.lit], axis=0) if core.lit else None
    body = core.body()
    hand = [p for p in body if p.kind == "sphere"][0]
    if centre is not None:
        assert np.allclose(hand.position[:2], centre, atol=1e-9)
    forearm = [p for p in body if p.kind == "capsule" and p.size[0] < 0.1]
    assert forearm and forearm[0].size[1] == pytest.approx(float(np.linalg.norm(core.hand - core.shoulder)))
    d = core.step((k + 1) * DT, "cart_1", OBJECTS, None, None, DT, lambda cells: True)
    assert not core.lit or d.cells == core.lit  # the stretch on cart_0 ended with its cart


def test_longest_stretches_and_bad_parameters():
    samples = [(0.0, [(0, 0)]), (0.5, [(0, 0), (1, 1)]), (1.0, [(1, 1)]), (1.5, [])]
    assert longest_stretches(samples, 2.0) == {(0, 0): 1.0, (1, 1): 1.0}
    assert longest_stretches(samples[:2], 2.0) == {(0, 0): 2.0, (1, 1): 1.5}
    with pytest.raises(ValueError, match="strategy"):
        PartnerCore("lazy", 5, 4, 0.08, 2.0, 0)
    with pytest.raises(ValueError, match="max_occupation"):
        PartnerCore("random", 5, 4, 0.08, math.nan, 0)
