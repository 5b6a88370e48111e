"""A rerun (.rrd) recording of a recorded cart-clearing trial, over simulated time.

Entities: ``world/bins/<bin>/<floor|wall_neg_x|...>`` and ``world/cart`` (boxes; the cart while one is at the station),
``world/arm/<link>`` (each link's collision primitives under its transform, the mount and the
tool among them, from the recorded joint positions through the arm's forward kinematics),
``world/objects/<id>`` (one box per cell; moving with the tool while held, cleared once gone),
``world/partner/cells`` (the columns over the lit cells), ``world/infractions`` (a point on the
offending link, at its time), ``infractions`` and ``events`` (text logs), ``labels`` (the
monitor's label sets).  Written to a file through a RecordingStream with a file sink: no viewer
is spawned, nothing is sent anywhere (open the file with ``rerun FILE``); analytics are off.
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import Any

import numpy as np

from .checker import seconds
from .clearance import compose
from .geometry import matrix_to_quat, quat_to_matrix, static_boxes, yaw_quat
from .instance import ProblemInstance
from .partner import COLUMN_HEIGHT

COLOURS = {"bin": [120, 120, 200], "cart": [150, 110, 70], "object": [40, 170, 60], "held": [250, 180, 30],
           "arm": [180, 180, 190], "mount": [90, 90, 220], "tool": [220, 60, 60], "lit": [255, 230, 60, 90]}


def _rr():
    os.environ.setdefault("RERUN_ANALYTICS", "false")  # rerun writes analytics under HOME otherwise
    import rerun as rr

    return rr


def _quat(rr, q) -> Any:
    return rr.Quaternion(xyzw=[float(v) for v in q])


def _shapes(rr, shapes, colour) -> list[tuple[str, Any]]:
    """rerun archetypes of a link's primitives (ArmGeometry shapes), in the link's frame."""
    out = []
    for k, s in enumerate(shapes):
        centre = [s.origin.position.x, s.origin.position.y, s.origin.position.z]
        q = _quat(rr, [s.origin.orientation.x, s.origin.orientation.y, s.origin.orientation.z, s.origin.orientation.w])
        if s.type == "box":
            arch = rr.Boxes3D(centers=[centre], half_sizes=[[v / 2 for v in s.size]], quaternions=[q], colors=[colour])
        elif s.type == "sphere":
            arch = rr.Ellipsoids3D(centers=[centre], half_sizes=[[s.size[0]] * 3], colors=[colour])
        elif s.type == "cylinder":
            arch = rr.Cylinders3D(lengths=[s.size[1]], radii=[s.size[0]], centers=[centre], quaternions=[q], colors=[colour])
        else:  # capsule: rerun's capsules start at the origin and run along +z
            start = np.array(centre) + quat_to_matrix(q.xyzw)[:, 2] * (-s.size[1] / 2)
            arch = rr.Capsules3D(lengths=[s.size[1]], radii=[s.size[0]], translations=[start.tolist()], quaternions=[q],
                                 colors=[colour])
        out.append((f"shape_{k}", arch))
    return out


def _cell_boxes(rr, cells, height: float, s: float, colour) -> Any:
    return rr.Boxes3D(centers=[[(r + 0.5) * s, (c + 0.5) * s, height / 2] for r, c in cells],
                      half_sizes=[[s / 2, s / 2, height / 2]] * len(cells), colors=[colour])


def record_trial(trial: dict, out: str | Path, every: int = 1) -> Path:
    """Write the .rrd of one trial record (as in a results file); `every` thins the steps."""
    from .world import ArmKinematics

    rr = _rr()
    inst = ProblemInstance.from_json(trial["problem_instance"], "problem_instance")
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    rec = rr.RecordingStream("fmrc_cart_clearing", recording_id=f"trial-{trial.get('trial_seed', 0)}")
    rec.save(str(out))
    g, s = inst.cart, inst.cart.cell_size
    cart_frame = (tuple(g.origin), yaw_quat(g.yaw))
    for name, centre, size, _ in static_boxes(inst, cart_present=False):
        path = name.replace(".", "/").replace("+", "_pos_").replace("-", "_neg_").replace("__", "_")
        rec.log(f"world/bins/{path}", rr.Boxes3D(centers=[centre.tolist()], half_sizes=[(size / 2).tolist()],
                                                  colors=[COLOURS["bin"]]), static=True)
    kin = ArmKinematics(inst)
    try:
        geometry = kin.geometry()
        for link in geometry.links:
            colour = COLOURS.get(link.name, COLOURS["arm"])
            for sub, arch in _shapes(rr, link.shapes, colour):
                rec.log(f"world/arm/{link.name}/{sub}", arch, static=True)
        objects = {o.id: o for cart in inst.carts for o in cart.objects}
        cart_of = {o.id: cart.id for cart in inst.carts for o in cart.objects}
        t0 = seconds(trial["start_time"]) if trial.get("start_time") is not None else 0.0
        events = sorted(trial.get("events") or [], key=lambda e: seconds(e["time"]))
        infractions = sorted((trial.get("monitor") or {}).get("infractions") or [],
                             key=lambda f: seconds(f["header"]["stamp"]))
        rows = list(trial.get("trajectory") or [])
        held: tuple[str, tuple] | None = None  # (object, its frame in the tool's)
        ev = fi = 0
        poses = None
        for k, row in enumerate(rows):
            t = seconds(row[:2])
            q = row[2:]
            rec.set_time("sim_time", duration=t - t0)
            poses = kin.link_poses(q)
            tool = poses[-1]
            while ev < len(events) and seconds(events[ev]["time"]) <= t + 1e-9:
                e = events[ev]
                ev += 1
                held = _event(rr, rec, e, inst, objects, cart_of, cart_frame, tool, held)
            while fi < len(infractions) and seconds(infractions[fi]["header"]["stamp"]) <= t + 1e-9:
                f = infractions[fi]
                fi += 1
                names = [link.name for link in geometry.links]
                at = poses[names.index(f["link"])][0] if f["link"] in names else tool[0]
                rec.log("world/infractions", rr.Points3D([list(at)], radii=[0.02], colors=[[255, 0, 0]],
                                                         labels=[f"{f['link']}-{f['obstacle']}"]))
                rec.log("infractions", rr.TextLog(f"{f['kind']}: {f['link']} {f['distance'] * 1000:.1f} mm from "
                                                  f"{f['obstacle']} (needs {f['required'] * 1000:.0f})", level="WARN"))
            if k % max(1, every) and k != len(rows) - 1:
                continue
            for link, (p, o) in zip(geometry.links, poses, strict=True):
                rec.log(f"world/arm/{link.name}", rr.Transform3D(translation=list(p), quaternion=_quat(rr, o)))
            if held is not None:
                p, R = compose(tool, held[1])
                rec.log(f"world/objects/{held[0]}", rr.Transform3D(translation=p.tolist(),
                                                                    mat3x3=R.tolist()))
        for sec, nsec, labels in (trial.get("monitor") or {}).get("labels") or []:
            rec.set_time("sim_time", duration=sec + nsec * 1e-9 - t0)
            rec.log("labels", rr.TextLog(" ".join(labels) or "-"))
        for sec, nsec, cells in trial.get("occupied") or []:
            rec.set_time("sim_time", duration=sec + nsec * 1e-9 - t0)
            if cells:
                rec.log("world/partner/cells", rr.Transform3D(translation=list(cart_frame[0]),
                                                              quaternion=_quat(rr, cart_frame[1])))
                rec.log("world/partner/cells", _cell_boxes(rr, cells, COLUMN_HEIGHT, s, COLOURS["lit"]))
            else:
                rec.log("world/partner/cells", rr.Clear(recursive=False))
    finally:
        kin.close()
    rec.flush()
    rec.disconnect()
    return out


def _event(rr, rec, e: dict, inst: ProblemInstance, objects: dict, cart_of: dict, cart_frame, tool, held):
    """Log one record event; return the held object (id, its frame in the tool frame) after it."""
    kind, s = e.get("kind"), inst.cart.cell_size
    text = ", ".join(f"{k}={v}" for k, v in e.items() if k not in ("time", "t", "kind", "tip"))
    rec.log("events", rr.TextLog(f"{kind}: {text}"))
    if kind == "cart_arrived":
        cart = next(c for c in inst.carts if c.id == e["cart"])
        size = np.array([inst.cart.rows * s, inst.cart.cols * s, inst.cart.origin[2]])
        rec.log("world/cart", rr.Transform3D(translation=list(cart_frame[0]), quaternion=_quat(rr, cart_frame[1])))
        rec.log("world/cart", rr.Boxes3D(centers=[[size[0] / 2, size[1] / 2, -size[2] / 2]],
                                         half_sizes=[(size / 2).tolist()], colors=[COLOURS["cart"]]))
        for o in cart.objects:
            rec.log(f"world/objects/{o.id}", rr.Transform3D(translation=list(cart_frame[0]),
                                                           quaternion=_quat(rr, cart_frame[1])))
            rec.log(f"world/objects/{o.id}", _cell_boxes(rr, o.cells, o.height, s, COLOURS["object"]))
    elif kind == "cart_left":
        rec.log("world/cart", rr.Clear(recursive=False))
        for oid in e.get("remaining") or []:
            rec.log(f"world/objects/{oid}", rr.Clear(recursive=False))
    elif kind == "grasp" and e.get("success") and e.get("object") in objects:
        o = objects[e["object"]]
        tool_R = quat_to_matrix(tool[1])
        rel_p = tool_R.T @ (np.asarray(cart_frame[0]) - np.asarray(tool[0]))
        rel_R = tool_R.T @ quat_to_matrix(cart_frame[1])
        rec.log(f"world/objects/{o.id}", _cell_boxes(rr, o.cells, o.height, s, COLOURS["held"]))
        return o.id, (tuple(rel_p), tuple(matrix_to_quat(rel_R)))
    elif kind in ("release", "partner_take") and e.get("object") in objects and (kind == "release" or e.get("accepted")):
        rec.log(f"world/objects/{e['object']}", rr.Clear(recursive=False))
        return None if held is not None and held[0] == e["object"] else held
    return held


def record_results(path: str | Path, out: str | Path, trial: int = 0, every: int = 1) -> Path:
    from ...results import load

    return record_trial(load(path)["trials"][trial], out, every)


def entity_paths(rrd: str | Path) -> set[str]:
    """Entity paths stored in an .rrd file (read back with rerun's own reader)."""
    from ..dubins_traffic.replay import entity_paths as read

    return read(rrd)
