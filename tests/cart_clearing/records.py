"""Hand-made cart-clearing trial records (the runner's record layout, docs/cart_clearing.md) for the
checker, scorer and replay tests: one instance with two carts, events written as (seconds, kind, fields)."""

from __future__ import annotations

from typing import Any

from fmrc.domains.cart_clearing.instance import ProblemInstance

T0 = 100  # the trial's start, s of simulated time


def instance(partner: str = "random", variant: str = "on_ready") -> ProblemInstance:
    return ProblemInstance.from_json({
        "time_limit": 60.0, "clearance": 0.02, "period": 0.05,
        "cart": {"rows": 3, "cols": 2, "cell_size": 0.08},
        "bins": [{"id": "bin_a", "position": [0.0, 0.5], "size": [0.2, 0.2], "height": 0.2},
                 {"id": "bin_b", "position": [0.0, -0.5], "size": [0.2, 0.2], "height": 0.2}],
        "carts": [
            {"id": "cart_0", "objects": [
                {"id": "o1", "cells": [[0, 0], [0, 1]], "height": 0.05, "mass": 0.2, "priority": 0, "bin": "bin_a"},
                {"id": "o2", "cells": [[2, 0]], "height": 0.04, "mass": 0.2, "priority": 1, "bin": "bin_b"}]},
            {"id": "cart_1", "objects": [
                {"id": "o3", "cells": [[1, 1]], "height": 0.05, "mass": 0.2, "priority": 0, "bin": "bin_b"}]}],
        "grasp": {"max_attempts": 3},
        "arrival": {"variant": variant, "travel_time": 1.0, "times": [0.0, 20.0] if variant == "rate" else []},
        "partner": {"strategy": partner, "max_occupation": 2.0},
    })


def stamp(t: float) -> list[int]:
    whole = int(T0 + t)
    return [whole, int(round((T0 + t - whole) * 1e9))]


def event(t: float, kind: str, **fields: Any) -> dict[str, Any]:
    return {"time": stamp(t), "t": t, "kind": kind, **fields}


def good_events() -> list[dict[str, Any]]:
    """Both carts processed right: o1 then o2 (o1 at the second attempt), then o3."""
    return [
        event(0.1, "ready", success=True),
        event(1.1, "cart_arrived", cart="cart_0"),
        event(2.0, "grasp", object="o1", success=False, attempt=1, reason="failed"),
        event(2.5, "grasp", object="o1", success=True, attempt=2),
        event(3.0, "bin_signal", object="o1", bin="bin_a"),
        event(5.0, "release", object="o1", outcome="deposit", bin="bin_a", signalled="bin_a", correct=True),
        event(6.0, "grasp", object="o2", success=True, attempt=1),
        event(6.5, "bin_signal", object="o2", bin="bin_b"),
        event(8.0, "release", object="o2", outcome="deposit", bin="bin_b", signalled="bin_b", correct=True),
        event(8.2, "done", success=True),
        event(8.2, "cart_left", cart="cart_0", remaining=[], why="done"),
        event(8.3, "ready", success=True),
        event(9.3, "cart_arrived", cart="cart_1"),
        event(10.0, "grasp", object="o3", success=True, attempt=1),
        event(10.5, "bin_signal", object="o3", bin="bin_b"),
        event(12.0, "release", object="o3", outcome="deposit", bin="bin_b", signalled="bin_b", correct=True),
    ]


def infraction(t: float, link: str = "link_6", obstacle: str = "object:o2", distance: float = 0.011) -> dict[str, Any]:
    return {"header": {"stamp": {"sec": stamp(t)[0], "nanosec": stamp(t)[1]}, "frame_id": "world"},
            "kind": "clearance", "link": link, "obstacle": obstacle, "distance": distance, "required": 0.02}


def record(events: list[dict[str, Any]] | None = None, infractions: list[dict[str, Any]] | None = None,
           monitor: bool = True, **inst: Any) -> dict[str, Any]:
    rec: dict[str, Any] = {
        "problem_instance": instance(**inst).to_dict(), "seed": 1, "trial_seed": 7, "instance_number": 0,
        "clock": "lockstep", "period": 0.05, "start_time": stamp(0.0), "end_reason": "time_limit", "steps": 1200,
        "joint_names": [f"j{i}" for i in range(7)],
        "trajectory": [[*stamp(k * 0.05), *([0.1 * k] * 7)] for k in range(0, 1201, 100)],
        "events": good_events() if events is None else events,
    }
    if monitor:
        infr = infractions or []
        rec["monitor"] = {"instance_stamp": {"sec": T0, "nanosec": 0}, "steps": 1200,
                          "min_distance": min([0.031] + [f["distance"] for f in infr]), "summary": {},
                          "infractions": infr, "labels": []}
    return rec
