"""Cart clearing: simulation speed against real time with the arm and 20 objects, and lockstep
control steps per second over the bus.

In-process part: the runner core (pybullet world, carts, grasps, every message built and
JSON-encoded as the node publishes it) plays a 5 x 4 cart of 20 one-cell objects with the scripted
test controller (tests/cart_clearing/scripted.py: it really picks and places); the clearance
monitor's core (``monitor.MonitorCore``, python-fcl) observes every state when this installation
has it.  Speed = simulated seconds / wall seconds of the runner's (and monitor's) work; the
controller's time is measured apart.  The baseline, run in the same invocation, is the same loop
with the arm held still: the ratio says what moving, picking and carrying cost.

Bus part: a `fmrc run cart-clearing --clock lockstep` session of the same cart with the scripted
controller (and the monitor and the partner, when installed); its record's
``lockstep_steps_per_s`` is control steps per second through Zenoh, x period = speed vs real time.

    .venv/bin/python tools/bench/cart_sim.py [--steps 1200] [--session]
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(REPO))

from fmrc.bus import codec  # noqa: E402
from fmrc.domains.cart_clearing import protocol as P  # noqa: E402
from fmrc.domains.cart_clearing.instance import (  # noqa: E402
    Arrival,
    Bin,
    Cart,
    CartObject,
    Perception,
    ProblemInstance,
    TrialsConfig,
)
from fmrc.domains.cart_clearing.messages import Float64MultiArray  # noqa: E402
from fmrc.domains.cart_clearing.runner import CartCore  # noqa: E402
from fmrc.events import Publish, TrialDone  # noqa: E402
from fmrc.msgs import Mode  # noqa: E402
from tests.cart_clearing.scripted import Picker  # noqa: E402

try:
    from fmrc.domains.cart_clearing.monitor import MonitorCore  # the clearance monitor (python-fcl)
except ImportError:
    MonitorCore = None

BINS = [Bin(id="b0", position=(0.25, 0.45), size=(0.18, 0.18), height=0.2),
        Bin(id="b1", position=(0.25, -0.45), size=(0.18, 0.18), height=0.2)]


def cart_of(n: int, rows: int = 5, cols: int = 4) -> Cart:
    cells = [(r, c) for r in range(rows) for c in range(cols)][:n]
    return Cart(id="c0", objects=[CartObject(id=f"o{k}", cells=[cell], height=0.05, mass=0.3, priority=k % 3,
                                             bin=BINS[k % 2].id) for k, cell in enumerate(cells)])


def instance(n_objects: int) -> ProblemInstance:
    return ProblemInstance(bins=BINS, carts=[cart_of(n_objects)], time_limit=3600.0, clearance=0.01,
                           arrival=Arrival(variant="on_done", travel_time=0.0), perception=Perception(delay=0.0),
                           bin_signal_delay=0.1)


def play(n_objects: int, steps: int, with_monitor: bool, pick: bool = True) -> dict:
    """Play `steps` steps (or until the cart is cleared); `pick` False: the controller holds the arm still."""
    inst = instance(n_objects)
    core = CartCore(TrialsConfig(number_trials=1), 1, clock="lockstep", instances=[inst])
    events = core.begin(0)
    geometry = next(e.msg for e in events if e.name == P.ARM_GEOMETRY)
    picker = Picker(inst.public())
    monitor = MonitorCore(inst, geometry) if with_monitor and MonitorCore is not None else None
    ok, events = core.handle_mode(Mode.START, 0, "bench")
    t_core = t_enc = t_mon = t_ctl = 0.0
    cpu_sim = 0.0  # CPU seconds of the runner and the monitor (a loaded machine stretches wall time, not this)
    record = None
    for _ in range(steps):
        c0, p0 = time.perf_counter(), time.process_time()
        payloads = [codec.encode(e.msg) for e in events if isinstance(e, Publish)]
        c1 = time.perf_counter()
        scene = None
        for e in events:
            if isinstance(e, Publish):
                if e.name == P.OBJECTS:
                    picker.objects = e.msg
                elif e.name == P.STATUS:
                    picker.status = e.msg
                elif e.name == P.BIN_SIGNAL:
                    picker.signals[e.msg.object] = e.msg.bin
                elif e.name == P.SCENE:
                    scene = e.msg
            elif isinstance(e, TrialDone):
                record = e.record
        if record is not None:
            break
        if monitor is not None and scene is not None:
            monitor.observe(scene)
        c2, p2 = time.perf_counter(), time.process_time()
        q = core.trial.q.copy()
        target, service = picker.act(q) if pick else (q, None)
        c3, p3 = time.perf_counter(), time.process_time()
        events = []
        if service is not None:
            reply, more = core.handle_trigger(service, 0, "bench")
            events += more
            picker.replied(service, reply, q)
        c4 = time.perf_counter()
        events += core.handle_command(Float64MultiArray(target.tolist()), 0, "bench")
        events += core.step(wall_ns=0)
        c5, p5 = time.perf_counter(), time.process_time()
        cpu_sim += (p2 - p0) + (p5 - p3)
        t_enc += c1 - c0
        t_mon += c2 - c1
        t_ctl += c3 - c2
        t_core += (c4 - c3) + (c5 - c4)
        del payloads
    n = record["steps"] if record is not None else core.trial.steps
    carts = record["carts"] if record is not None else core.trial.carts
    sim_s = n * inst.period
    placed = sum(o == "right_bin" for o in carts[0]["objects"].values())
    picker.close()
    core.world.close()
    return {"objects": n_objects, "steps": n, "sim_s": sim_s, "placed": placed,
            "runner_ms_per_step": 1e3 * (t_core + t_enc) / n, "monitor_ms_per_step": 1e3 * t_mon / n,
            "controller_ms_per_step": 1e3 * t_ctl / n,
            "speed_runner": sim_s / (t_core + t_enc), "speed_runner_monitor": sim_s / (t_core + t_enc + t_mon),
            "speed_cpu": sim_s / cpu_sim,
            "monitor": monitor is not None}


def session(n_objects: int, seconds: float) -> dict:
    conf = {"version": 0, "problem_domain": "cart_clearing", "number_trials": 1, "carts_bounds": [1, 1],
            "rows_bounds": [5, 5], "cols_bounds": [4, 4], "fill_bounds": [n_objects / 20, n_objects / 20],
            "object_cells_bounds": [1, 1], "time_limit_bounds": [seconds, seconds], "arrival_variants": ["on_done"],
            "travel_time_bounds": [0.0, 0.0], "perception_delay_bounds": [0.0, 0.0],
            "bin_signal_delay_bounds": [0.1, 0.1], "object_time": 0}
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "conf.json"
        path.write_text(json.dumps(conf))
        results = Path(tmp) / "r.json"
        from fmrc.bus import free_tcp_endpoint

        began = time.monotonic()
        subprocess.run([sys.executable, "-m", "fmrc", "run", "cart-clearing", "--trialconf", str(path), "--seed", "1",
                        "--clock", "lockstep", "--controller", "tests.cart_clearing.scripted", "--results",
                        str(results), "--listen", free_tcp_endpoint()], cwd=REPO, check=True, capture_output=True,
                       timeout=600)
        wall = time.monotonic() - began
        trial = json.loads(results.read_text())["trials"][0]
    objects = [o for c in trial["carts"] for o in c["objects"].values()]
    return {"steps": trial["steps"], "lockstep_steps_per_s": trial.get("lockstep_steps_per_s"),
            "speed": trial.get("lockstep_steps_per_s", 0) * trial["period"], "session_wall_s": wall,
            "placed": objects.count("right_bin"), "objects": len(objects), "monitor": trial.get("monitor") is not None,
            "end_reason": trial["end_reason"]}


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--steps", type=int, default=1200, help="steps of the in-process part (default 1200: 60 s)")
    p.add_argument("--session", action="store_true", help="also the lockstep session over the bus")
    args = p.parse_args()
    print(f"clearance monitor core: {'included' if MonitorCore is not None else 'not in this installation'}")
    base = play(20, args.steps, with_monitor=True, pick=False)
    full = play(20, args.steps, with_monitor=True)
    for what, r in (("arm still", base), ("picking", full)):
        print(f"{what}: {r['objects']:2d} objects, {r['steps']} steps ({r['sim_s']:.0f} s simulated, {r['placed']} placed): "
              f"runner {r['runner_ms_per_step']:.3f} ms/step, monitor {r['monitor_ms_per_step']:.3f} ms/step, "
              f"controller {r['controller_ms_per_step']:.3f} ms/step; speed vs real time: runner "
              f"{r['speed_runner']:.1f}x, runner + monitor {r['speed_runner_monitor']:.1f}x (wall), "
              f"{r['speed_cpu']:.1f}x per CPU second of runner + monitor")
    ratio = full["runner_ms_per_step"] / base["runner_ms_per_step"]
    print(f"cost of moving, picking and carrying vs the arm still: runner x{ratio:.2f}"
          + (f", monitor x{full['monitor_ms_per_step'] / base['monitor_ms_per_step']:.2f}" if full["monitor"] else ""))
    print(f"target >= 5x real time with 20 objects (monitor included): {full['speed_runner_monitor']:.1f}x wall, "
          f"{full['speed_cpu']:.1f}x per CPU second -> {'met' if full['speed_runner_monitor'] >= 5 else 'NOT met'} "
          f"(load average now {os.getloadavg()[0]:.1f} on {os.cpu_count()} cores)")
    if full["monitor"]:
        print(f"clearance query cost per step (target < 2 ms): {full['monitor_ms_per_step']:.3f} ms")
    if args.session:
        s = session(20, 30.0)
        print(f"lockstep session over Zenoh (runner, scripted controller{', monitor' if s['monitor'] else ''}): "
              f"{s['steps']} steps at {s['lockstep_steps_per_s']:.0f} control steps/s = {s['speed']:.1f}x real time; "
              f"{s['placed']}/{s['objects']} placed, {s['end_reason']}, whole session {s['session_wall_s']:.1f} s")
    return 0


if __name__ == "__main__":
    sys.exit(main())
