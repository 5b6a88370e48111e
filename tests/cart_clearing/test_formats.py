"""Cart-clearing formats and generation: versioned Structs that refuse bad files with one line,
a seeded generator whose carts hold connected, disjoint footprints within the bounds, and the
footprint outlines that perception publishes."""

from __future__ import annotations

import json
import re

import msgspec
import numpy as np
import pytest

from fmrc.config import ConfigError, dump
from fmrc.domains.cart_clearing.generator import arrival_times, draw_instance, polyomino
from fmrc.domains.cart_clearing.geometry import footprint_polygon, matrix_to_quat, quat_to_matrix
from fmrc.domains.cart_clearing.instance import InstancesFile, ProblemInstance, TrialsConfig, connected
from fmrc.msgs import ProblemInstanceJSON

from ..conftest import REPO

BIN = {"id": "b0", "position": [0.25, 0.45], "size": [0.18, 0.18], "height": 0.2}


def instance_dict(**over) -> dict:
    obj = {"id": "o0", "cells": [[0, 0], [0, 1]], "height": 0.05, "mass": 0.2, "priority": 0, "bin": "b0"}
    base = {"version": 0, "bins": [BIN], "carts": [{"id": "c0", "objects": [obj]}]}
    base.update(over)
    return base


def test_an_instance_round_trips_and_public_leaves_the_carts_out():
    inst = ProblemInstance.from_json(instance_dict())
    again = ProblemInstance.from_json(json.loads(msgspec.json.encode(inst)))
    assert again == inst
    pub = inst.public()
    assert pub.hidden and pub.carts == [] and pub.bins == inst.bins
    assert ProblemInstance.from_json(dump(pub)) == pub


@pytest.mark.parametrize("change, where", [
    ({"colour": "red"}, "colour"),
    ({"version": 1}, "version"),
    ({"clearance": -0.1}, "clearance"),
    ({"bins": []}, "bins"),
    ({"carts": [{"id": "c0", "objects": [{"id": "o0", "cells": [[0, 0], [1, 1]], "height": 0.05, "mass": 0.2,
                                          "priority": 0, "bin": "b0"}]}]}, "4-connected"),
    ({"carts": [{"id": "c0", "objects": [{"id": "o0", "cells": [[9, 0]], "height": 0.05, "mass": 0.2,
                                          "priority": 0, "bin": "b0"}]}]}, "outside"),
    ({"carts": [{"id": "c0", "objects": [{"id": "o0", "cells": [[0, 0]], "height": 0.05, "mass": 0.2,
                                          "priority": 0, "bin": "nope"}]}]}, "nope"),
    ({"carts": [{"id": "c0", "objects": [
        {"id": "o0", "cells": [[0, 0]], "height": 0.05, "mass": 0.2, "priority": 0, "bin": "b0"},
        {"id": "o1", "cells": [[0, 0]], "height": 0.05, "mass": 0.2, "priority": 0, "bin": "b0"}]}]}, "also o0"),
    ({"arrival": {"variant": "rate", "times": [1.0, 2.0]}}, "arrival.times"),
    ({"arrival": {"variant": "sometimes"}}, "variant"),
])
def test_a_bad_instance_is_refused_with_one_line_naming_what_is_wrong(change, where):
    with pytest.raises(ConfigError) as err:
        ProblemInstance.from_json(instance_dict(**change), "inst.json")
    text = str(err.value)
    assert "\n" not in text and text.startswith("inst.json") and where in text


def test_a_bad_trials_configuration_is_refused(tmp_path):
    path = tmp_path / "conf.json"
    path.write_text(json.dumps({"version": 0, "problem_domain": "cart_clearing", "rows_bounds": [4, 2]}))
    with pytest.raises(ConfigError, match="rows_bounds: low 4 is above high 2"):
        TrialsConfig.load(path)
    path.write_text(json.dumps({"version": 0, "problem_domain": "dubins_traffic"}))
    with pytest.raises(ConfigError, match=re.escape("$.problem_domain")):
        TrialsConfig.load(path)


def test_the_generator_is_seeded_and_keeps_every_bound():
    conf = TrialsConfig(rows_bounds=(3, 5), cols_bounds=(2, 4), carts_bounds=(2, 4), object_cells_bounds=(1, 4),
                        priority_levels_bounds=(2, 3), arrival_variants=["rate"], bins_bounds=(2, 4))
    for seed in range(15):
        inst = draw_instance(conf, seed)
        assert draw_instance(conf, seed) == inst
        assert ProblemInstance.from_json(dump(inst)) == inst  # it passes its own checks
        g = inst.cart
        assert 3 <= g.rows <= 5 and 2 <= g.cols <= 4 and 2 <= len(inst.carts) <= 4 and 2 <= len(inst.bins) <= 4
        for cart in inst.carts:
            cells = [tuple(c) for o in cart.objects for c in o.cells]
            assert len(cells) == len(set(cells)) and cart.objects
            for o in cart.objects:
                assert 1 <= len(o.cells) <= 4 and connected(o.cells)
                assert all(0 <= r < g.rows and 0 <= c < g.cols for r, c in o.cells)
                assert 0 <= o.priority < 3 and o.bin in {b.id for b in inst.bins}
        assert len(inst.arrival.times) == len(inst.carts) and inst.arrival.times == sorted(inst.arrival.times)
    assert draw_instance(conf, 1) != draw_instance(conf, 2)


@pytest.mark.parametrize("variant", ["on_ready", "on_done", "rate"])
def test_the_time_limit_and_dwell_time_leave_object_time_per_object(variant):
    """No trial that no controller could finish: every cart served in turn (from its appearance, its
    travel, the perception delay and object_time s per object) fits in the time limit and every
    cart's service fits in its dwell time; with object_time 0 the drawn values stand."""
    conf = TrialsConfig(arrival_variants=[variant], time_limit_bounds=(20.0, 30.0), dwell_time_bounds=(10.0, 15.0),
                        carts_bounds=(3, 3), fill_bounds=(0.6, 0.6), object_time=5.0)
    raised = 0
    for seed in range(10):
        inst = draw_instance(conf, seed)
        a, end = inst.arrival, 0.0
        for k, cart in enumerate(inst.carts):
            serve = inst.perception.delay + 5.0 * len(cart.objects)
            end = max(a.times[k] if variant == "rate" else end, end) + a.travel_time + serve
            assert a.dwell_time is None or a.dwell_time >= serve - 1e-3
        assert inst.time_limit >= end - 1e-3 and inst.time_limit >= 20.0
        raised += inst.time_limit > 30.0
        drawn = draw_instance(msgspec.structs.replace(conf, object_time=0.0), seed)
        assert 20.0 <= drawn.time_limit <= 30.0 and drawn.carts == inst.carts
        assert msgspec.structs.replace(inst, time_limit=drawn.time_limit, arrival=drawn.arrival) == drawn
    assert raised == 10  # 3 carts of about 7 objects: 20-30 s could never be enough


def test_polyominoes_grow_connected_within_the_free_cells():
    rng = np.random.default_rng(3)
    free = {(r, c) for r in range(4) for c in range(4)} - {(1, 1), (2, 2)}
    for _ in range(200):
        cells = polyomino(rng, free, int(rng.integers(1, 7)))
        assert connected(cells) and set(cells) <= free and len(set(cells)) == len(cells)


def test_rate_arrivals_follow_the_mean_rate():
    """A homogeneous process (A = 0) of 6 carts/min: 600 arrivals take about 6000 s."""
    times = arrival_times(np.random.default_rng(5), 600, 6.0, 0.0, 60.0)
    assert times == sorted(times)
    assert 5400 < times[-1] < 6600
    # with A = 1 the rate vanishes once a period: no arrivals cluster there, but the mean is kept
    times = arrival_times(np.random.default_rng(6), 600, 6.0, 1.0, 60.0)
    assert 5400 < times[-1] < 6600


def _area(poly):
    return 0.5 * sum(x0 * y1 - x1 * y0 for (x0, y0), (x1, y1) in zip(poly, poly[1:] + poly[:1], strict=True))


@pytest.mark.parametrize("cells", [[(0, 0)], [(0, 0), (1, 0), (1, 1)], [(0, 0), (0, 1), (0, 2), (1, 1)],
                                   [(2, 1), (3, 1), (3, 2), (4, 2)], [(0, 0), (1, 0), (2, 0), (2, 1), (2, 2)]])
def test_the_footprint_outline_has_the_cells_area_and_is_counter_clockwise(cells):
    poly = footprint_polygon(cells, 0.1)
    assert _area(poly) == pytest.approx(0.01 * len(cells))
    assert all(round(v / 0.1, 9) == round(v / 0.1) for p in poly for v in p)  # on the grid
    xs, ys = zip(*poly, strict=True)
    assert min(xs) == pytest.approx(0.1 * min(r for r, _ in cells))
    assert max(ys) == pytest.approx(0.1 * (max(c for _, c in cells) + 1))


def test_rotations_round_trip():
    rng = np.random.default_rng(0)
    for _ in range(50):
        q = rng.normal(size=4)
        q /= np.linalg.norm(q)
        q = q if q[3] >= 0 else -q
        assert np.allclose(matrix_to_quat(quat_to_matrix(q)), q, atol=1e-9)


def test_an_instances_file_loads_and_the_protocol_example_is_a_public_instance(tmp_path):
    path = tmp_path / "carts.json"
    inst = draw_instance(TrialsConfig(), 4)
    path.write_bytes(msgspec.json.encode({"version": 0, "problem_domain": "cart_clearing", "instances": [inst]}))
    assert InstancesFile.load(path).instances == [inst]
    doc = (REPO / "docs" / "protocol.md").read_text()
    start = doc.index("### `cart_clearing_runner/probleminstance_JSON`")
    example = re.search(r"```json\n(.*?)```", doc[start:], flags=re.S).group(1)
    msg = msgspec.json.decode(example, type=ProblemInstanceJSON)
    assert ProblemInstance.from_json(json.loads(msg.problemjson)).hidden


def test_fmrc_plot_draws_an_instance_an_instances_file_and_a_results_trial(tmp_path):
    from fmrc.cli import main
    from fmrc.domains.cart_clearing.plot import load_instance

    inst = draw_instance(TrialsConfig(carts_bounds=(3, 3)), 8)
    single, many, results = tmp_path / "inst.json", tmp_path / "many.json", tmp_path / "r.json"
    single.write_bytes(msgspec.json.encode(inst))
    many.write_bytes(msgspec.json.encode({"version": 0, "problem_domain": "cart_clearing", "instances": [inst, inst]}))
    results.write_text(json.dumps({"version": 0, "trialconf": {"problem_domain": "cart_clearing"},
                                   "trials": [{"problem_instance": dump(inst)}]}))
    for path in (many, results):
        assert load_instance(path, 0) == inst
    with pytest.raises(ConfigError, match="instance 5"):
        load_instance(many, 5)
    out = tmp_path / "cart.png"
    assert main(["plot", str(single), "-o", str(out)]) == 0  # the domain's plotter claims the file
    assert out.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and out.stat().st_size > 20_000


def test_fmrc_run_refuses_bad_files_with_one_line_and_exit_2(tmp_path, capsys):
    from fmrc.cli import main

    bad = tmp_path / "conf.json"
    bad.write_text(json.dumps({"version": 0, "problem_domain": "cart_clearing", "carts_bounds": [3, 1]}))
    assert main(["run", "cart-clearing", "--trialconf", str(bad), "--results", str(tmp_path / "r.json")]) == 2
    assert main(["run", "cart-clearing", "--instances", str(tmp_path / "none.json"),
                 "--results", str(tmp_path / "r.json")]) == 2
    assert main(["node", "cart-clearing-runner", "--trialconf", str(bad), "--results", str(tmp_path / "r.json")]) == 2
    lines = capsys.readouterr().err.strip().splitlines()
    assert len(lines) == 3 and "carts_bounds: low 3 is above high 1" in lines[0] and "none.json" in lines[1]
    assert not (tmp_path / "r.json").exists()
