"""The rerun recording of a trial, read back with rerun's own reader."""

from __future__ import annotations

from fmrc.domains.cart_clearing.replay import entity_paths, record_results
from fmrc.results import ResultsWriter

from .records import infraction, record, stamp


def test_recording_holds_arm_cart_objects_bins_partner_and_infractions(tmp_path):
    trial = record(infractions=[infraction(7.0, link="tool")])
    trial["occupied"] = [[*stamp(k * 0.5), [[1, 1]] if 4 <= k < 8 else []] for k in range(30)]
    trial["monitor"]["labels"] = [[*stamp(0.0), ["clear"]], [*stamp(7.0), ["clearance_violated", "present_cart_0"]]]
    results = tmp_path / "results.json"
    ResultsWriter(results, {"problem_domain": "cart_clearing"}).append(trial)
    rrd = record_results(results, tmp_path / "trial.rrd")
    paths = entity_paths(rrd)
    assert {"/world/bins/bin_a/floor", "/world/bins/bin_b/wall_pos_y", "/world/cart", "/world/partner/cells",
            "/world/infractions", "/infractions", "/labels", "/events"} <= paths
    for oid in ("o1", "o2", "o3"):
        assert f"/world/objects/{oid}" in paths
    arm = {p.split("/")[3] for p in paths if p.startswith("/world/arm/")}
    assert {"mount", "tool"} <= arm and len(arm) >= 9  # the base, 7 links, mount, tool
    assert any(p.startswith("/world/arm/tool/shape_") for p in paths)
