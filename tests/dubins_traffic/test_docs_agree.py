"""docs/dubins_traffic.md and the code agree: what `1e999` is recorded as, the e-agents' params, the
lane geometry's numbers."""

from __future__ import annotations

import re

import numpy as np
import pytest

from fmrc.bus import DecodeError, decode
from fmrc.domains.dubins_traffic.instance import EAgentSpec, ProblemInstance, TrialsConfig
from fmrc.domains.dubins_traffic.lanes import LaneGeometry
from fmrc.domains.dubins_traffic.messages import Twist, Vector3
from fmrc.domains.dubins_traffic.roads import RoadNetwork
from fmrc.domains.dubins_traffic.runner import MaestroCore
from fmrc.msgs import Mode

from ..conftest import REPO

DOC = (REPO / "docs" / "dubins_traffic.md").read_text()


def test_1e999_is_malformed_on_the_wire_and_a_decoded_infinity_is_not_finite():
    assert "recorded as\n`malformed`" in DOC or "recorded as `malformed`" in " ".join(DOC.split())
    with pytest.raises(DecodeError, match="Number out of range"):
        decode(b'{"linear": {"x": 1e999}, "angular": {"z": 0}}', Twist)
    conf = TrialsConfig.from_dict({"version": 0, "problem_domain": "dubins_traffic",
                                   "rnd": {"version": 0, "length": 3, "transform": [0, 0, 0], "shape": [2, 2]},
                                   "duration_bounds": [1, 1], "number_trials": 1})
    core = MaestroCore(conf, 1, clock="lockstep")
    core.begin(1)
    core.handle_mode(int(Mode.START), 1)
    core.handle_velocity("ego", Twist(Vector3(float("inf")), Vector3()), 1)
    assert core.trial.rejected_counts == {"not_finite": 1} and core.trial.u[0] == 0.0


def test_the_documented_e_agent_params_are_the_ones_it_accepts():
    documented = set(re.findall(r"^\| `(\w+)` \| [^|]+ \| [^|]+ \|$", DOC.split("| param |")[1].split("\n\n")[0], re.M))
    net = RoadNetwork.from_segments([[0, 0, 1, 0]], 3.0)
    inst = ProblemInstance(goals=((1, 0),), rnd=net, e_agents=(EAgentSpec("a", "x/wander", "wander", {}),))
    from fmrc.domains.dubins_traffic.eagents import EAgent

    with pytest.raises(ValueError, match=r"known: \[(.*)\]") as refused:
        EAgent("a", inst, "wander", {"no_such_param": 1}, seed=0)
    known = set(re.findall(r"'(\w+)'", refused.value.args[0].split("known:")[1]))
    assert documented == known
    for strategy in ("wander", "blocker", "follower"):
        assert f"| `{strategy}` |" in DOC


def test_the_documented_lane_numbers():
    w = 0.3
    geo = LaneGeometry(RoadNetwork.from_segments([[0, 0, 1, 0]], 3.0), w)
    assert geo.lane_width == 2 * w and geo.half_width == 2 * w  # lanes 2w, road 4w, squares of side 4w
    assert "| road width (rules 7.1) | 4w | 1.2 m |" in DOC and "1.8 m for length 3" in DOC
    right = geo.locate([1.5, -w, 0.0])  # travelling +x along (0,0)->(1,0), the right lane is below
    left = geo.locate([1.5, +w, 0.0])
    assert (right.side, left.side) == ("right", "left")
    assert geo.locate([0.1, 0.0, 0.0]).side is None  # inside the square: no lane
    assert geo.locate([3.0 + 2 * w - 0.01, 0.0, 0.0]).on_road and not geo.locate([3.0 + 2 * w + 0.01, 0, 0]).on_road
    net = RoadNetwork.from_segments([[0, 0, 1, 0], [1, 0, 2, 0], [2, 0, 2, 1]], 3.0, (0.5, -1, 0.4))
    assert np.allclose(net.to_world([2, 1]), [4.86, 4.10], atol=0.005)
