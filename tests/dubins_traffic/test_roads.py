"""Road network description: both containers, grid rule, segments, transform, graph."""

import math

import numpy as np
import pytest

from fmrc.domains.dubins_traffic.roads import (
    RoadNetwork,
    grid_segments,
    intersection_name,
    load_rnd,
    parse_rnd_text,
    save_rnd,
    segment_name,
)

from ..conftest import fixture_path as fixture

# The rules' example instance (section 7.3) lists the grid of shape [3, 4] in the reference's order.
RULES_GRID_3x4 = [
    [0, 0, 1, 0], [0, 0, 0, 1], [0, 1, 1, 1], [0, 1, 0, 2], [1, 0, 2, 0], [1, 0, 1, 1], [1, 1, 2, 1],
    [1, 1, 1, 2], [2, 0, 3, 0], [2, 0, 2, 1], [2, 1, 3, 1], [2, 1, 2, 2], [0, 2, 1, 2], [1, 2, 2, 2],
    [2, 2, 3, 2], [3, 0, 3, 1], [3, 1, 3, 2],
]  # fmt: skip


def test_fixture_containers_agree():
    from_json = load_rnd(fixture("dubins_traffic-rnd-square.json"))
    from_text = load_rnd(fixture("dubins_traffic-rnd-square.rnd"))
    assert from_json == from_text
    assert from_json.segments == ((0, 0, 0, 1), (0, 1, 1, 1), (1, 1, 1, 0), (1, 0, 0, 0))
    assert from_json.length == 5.0 and from_json.shape == (2, 2) and from_json.transform == (0.0, 0.0, 0.0)


@pytest.mark.parametrize("name", ["dubins_traffic-rnd-square.json", "dubins_traffic-rnd-square.rnd"])
def test_round_trip_both_containers(name):
    net = load_rnd(fixture(name))
    via_json = RoadNetwork.from_json_text(net.to_json_text())
    via_text = RoadNetwork.from_rnd_text(net.to_rnd_text())
    assert via_json == net and via_text == net
    assert RoadNetwork.from_rnd_text(via_json.to_rnd_text()) == RoadNetwork.from_json_text(
        via_text.to_json_text()
    )
    # order and direction of segments survive, not just the set of roads
    assert via_text.segments == net.segments


def test_files_round_trip_and_shape_only_stays_shape_only(tmp_path):
    net = RoadNetwork.from_dict({"version": 0, "length": 2.5, "transform": [1, -2, 0.25], "shape": [2, 3]})
    for suffix in (".json", ".rnd"):
        path = tmp_path / f"net{suffix}"
        save_rnd(net, path)
        back = load_rnd(path)
        assert back == net and not back.explicit_segments
        assert "segments" not in back.to_dict()
        save_rnd(net, path, with_segments=True)
        assert load_rnd(path).explicit_segments and load_rnd(path) == net


def test_plaintext_parser_reads_comments_and_trailing_segments():
    text = """
    # comment line
    version: 0   # trailing comment
    length: 1.5
    transform: 3 4 -0.5
    segments:
    # a comment between rows
    0 0 1 0
    1 0 1 1   # another
    """
    data = parse_rnd_text(text)
    assert data == {
        "version": 0,
        "length": 1.5,
        "transform": [3, 4, -0.5],
        "segments": [[0, 0, 1, 0], [1, 0, 1, 1]],
    }
    assert RoadNetwork.from_rnd_text(text).shape == (2, 2)


def test_grid_rule_matches_the_rules_example():
    assert [list(s) for s in grid_segments(3, 4)] == RULES_GRID_3x4
    net = RoadNetwork.from_dict({"version": 0, "length": 3, "transform": [0, 0, 0], "shape": [3, 4]})
    assert [list(s) for s in net.segments] == RULES_GRID_3x4


@pytest.mark.parametrize("rows", range(1, 6))
@pytest.mark.parametrize("cols", range(1, 6))
def test_grid_count_and_coverage(rows, cols):
    segs = grid_segments(rows, cols)
    assert len(segs) == rows * (cols - 1) + cols * (rows - 1)
    assert len(set(segs)) == len(segs)
    for x0, y0, x1, y1 in segs:
        assert (
            abs(x1 - x0) + abs(y1 - y0) == 1
            and min(x0, x1) >= 0
            and max(x0, x1) < cols
            and max(y0, y1) < rows
        )


def test_segments_are_honoured_with_shape():
    rows = [[0, 0, 1, 0], [1, 1, 1, 0], [2, 1, 1, 1]]
    net = RoadNetwork.from_dict(
        {"version": 0, "length": 3, "transform": [0, 0, 0], "shape": [2, 3], "segments": rows}
    )
    assert [list(s) for s in net.segments] == rows
    assert len(net.segments) != len(grid_segments(2, 3))


def test_shape_is_derived_and_checked_against_segments():
    rows = [[2, 5, 3, 5], [3, 5, 3, 7]]  # long segment, offset origin: x 2..3, y 5..7
    net = RoadNetwork.from_dict({"version": 0, "length": 1, "transform": [0, 0, 0], "segments": rows})
    assert net.shape == (3, 2)
    with pytest.raises(ValueError, match="inconsistent"):
        RoadNetwork.from_dict(
            {"version": 0, "length": 1, "transform": [0, 0, 0], "shape": [2, 3], "segments": rows}
        )


def test_float_length_is_not_truncated():
    net = RoadNetwork.from_dict({"version": 0, "length": 2.75, "transform": [0, 0, 0], "shape": [2, 2]})
    assert net.length == 2.75
    assert RoadNetwork.from_rnd_text(net.to_rnd_text()).length == 2.75
    np.testing.assert_allclose(net.to_world([1, 1]), [2.75, 2.75])


def test_rigid_transform_is_not_scaled():
    net = RoadNetwork.grid(2, 2, length=2.0, transform=(1.0, 2.0, math.pi / 2))
    np.testing.assert_allclose(net.to_world([0, 0]), [1.0, 2.0])
    np.testing.assert_allclose(net.to_world([1, 0]), [1.0, 4.0], atol=1e-12)
    np.testing.assert_allclose(net.to_world([[1, 1], [0, 1]]), [[-1.0, 4.0], [-1.0, 2.0]], atol=1e-12)
    pts = np.random.default_rng(0).uniform(-5, 5, size=(20, 2))
    np.testing.assert_allclose(net.to_grid(net.to_world(pts)), pts, atol=1e-12)
    assert net.segment_heading((0, 0, 1, 0)) == pytest.approx(math.pi / 2)
    assert net.segment_heading((0, 1, 0, 0)) == pytest.approx(0.0, abs=1e-12)


def test_names():
    assert segment_name((0, -1, 2, 3)) == "s_0_-1_2_3"
    assert intersection_name((4, 5)) == "t_4_5"


def test_graph_queries():
    net = RoadNetwork.grid(3, 3, 1.0)
    assert net.neighbours((1, 1)) == ((0, 1), (1, 0), (1, 2), (2, 1))
    assert net.degree((1, 1)) == 4 and net.degree((0, 0)) == 2 and net.degree((1, 0)) == 3
    assert set(net.segments_at((0, 0))) == {(0, 0, 1, 0), (0, 0, 0, 1)}
    assert net.segment_between((1, 0), (0, 0)) == (0, 0, 1, 0)
    assert net.segment_between((0, 0), (1, 1)) is None
    assert len(net.intersections) == 9 and net.is_connected()
    split = RoadNetwork.from_segments([[0, 0, 1, 0], [3, 0, 3, 1]], length=1.0)
    assert not split.is_connected()
    with pytest.raises(ValueError, match="not an intersection"):
        net.neighbours((5, 5))


BASE = {"version": 0, "length": 3, "transform": [0, 0, 0]}


@pytest.mark.parametrize(
    "data, message",
    [
        ({"length": 3, "transform": [0, 0, 0], "shape": [2, 2]}, r"missing required field `version` - at `\$`"),
        ({"version": 0, "transform": [0, 0, 0], "shape": [2, 2]}, r"missing required field `length`"),
        ({"version": 0, "length": 3, "shape": [2, 2]}, r"missing required field `transform`"),
        (BASE, "needs 'shape', 'segments'"),
        ({**BASE, "version": 1, "shape": [2, 2]}, r"Invalid enum value 1 - at `\$\.version`"),
        ({**BASE, "length": -1, "shape": [2, 2]}, r"Expected `float` > 0\.0 - at `\$\.length`"),
        ({**BASE, "length": 0, "shape": [2, 2]}, r"> 0\.0 - at `\$\.length`"),
        ({**BASE, "length": "3", "shape": [2, 2]}, r"Expected `float`, got `str` - at `\$\.length`"),
        ({**BASE, "length": True, "shape": [2, 2]}, r"got `bool` - at `\$\.length`"),
        ({**BASE, "transform": [0, 0], "shape": [2, 2]}, "transform"),
        ({**BASE, "transform": [0, 0, "x"], "shape": [2, 2]}, "transform"),
        ({**BASE, "shape": [2]}, "shape"),
        ({**BASE, "shape": [2, 0]}, r"Expected `int` >= 1 - at `\$\.shape\[1\]`"),
        ({**BASE, "shape": [2.5, 2]}, r"Expected `int`, got `float` - at `\$\.shape\[0\]`"),
        ({**BASE, "shape": [1, 1]}, "at least one segment"),
        ({**BASE, "segments": []}, r"length >= 1 - at `\$\.segments`"),
        ({**BASE, "segments": "0 0 1 0"}, r"got `str` - at `\$\.segments`"),
        ({**BASE, "segments": [[0, 0, 1]]}, r"length 4, got 3 - at `\$\.segments\[0\]`"),
        ({**BASE, "segments": [[0, 0, 0.5, 0]]}, r"Expected `int`, got `float` - at `\$\.segments\[0\]\[2\]`"),
        ({**BASE, "segments": [[0, 0, 0, 0]]}, "zero length"),
        ({**BASE, "segments": [[0, 0, 1, 1]]}, "diagonal"),
        ({**BASE, "segments": [[0, 0, 1, 0], [0, 0, 1, 0]]}, "duplicates"),
        ({**BASE, "segments": [[0, 0, 1, 0], [1, 0, 0, 0]]}, "duplicates"),
        ({**BASE, "segments": [[0, 1, 2, 1], [1, 0, 1, 2]]}, "cross or overlap"),
        ({**BASE, "segments": [[0, 0, 0, 2], [0, 1, 0, 3]]}, "passes through intersection"),
        ({**BASE, "segments": [[0, 0, 2, 0], [1, 0, 1, 1]]}, "passes through intersection"),
        ({**BASE, "shape": [2, 2], "colour": "red"}, "unknown field `colour`"),
    ],
)
def test_bad_rnd_is_rejected(data, message):
    with pytest.raises(ValueError, match=message):
        RoadNetwork.from_dict(data)


@pytest.mark.parametrize(
    "text, message",
    [
        ("version: 0\nlength: 3\ntransform: 0 0 0\nsegments:\n0 0 1 0\nshape: 1 2\n", "must be the last key"),
        ("version: 0\nlength: 3\ntransform: 0 0 0\nsegments:\n0 0 1\n", "needs 4 numbers"),
        ("version: 0\nlength: 3\ntransform: 0 0 0\nsegments: 0 0 1 0\n", "lines after 'segments:'"),
        ("version: 0\nlength: 3 4\ntransform: 0 0 0\nshape: 2 2\n", "takes one number"),
        ("version: 0\nlength: three\ntransform: 0 0 0\nshape: 2 2\n", "not a number"),
        ("version: 0\nversion: 0\nlength: 3\ntransform: 0 0 0\nshape: 2 2\n", "given twice"),
        ("version 0\n", "expected 'key: value'"),
        ("size: 3\n", "unknown key"),
    ],
)
def test_bad_plaintext_is_rejected(text, message):
    with pytest.raises(ValueError, match=message):
        RoadNetwork.from_rnd_text(text)


def test_bad_json_and_file_errors_name_the_file(tmp_path):
    with pytest.raises(ValueError, match="RND: Input data was truncated"):
        RoadNetwork.from_json_text("{")
    path = tmp_path / "bad.rnd"
    path.write_text("version: 0\nlength: 3\ntransform: 0 0 0\nsegments:\n0 0 1 1\n")
    with pytest.raises(ValueError, match="bad.rnd.*diagonal"):
        load_rnd(path)
