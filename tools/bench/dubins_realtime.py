"""Dubins traffic in real time over the bus: the maestro's and the monitor's CPU share and step timing.

The issue's target: simulator plus monitor with 50 e-agents at 20 Hz in real
time using under half of one core.  This runs `fmrc run dubins-traffic
--clock realtime` (maestro, monitor, pose tracker, the reference controller
and every e-agent as its own process, over a real Zenoh session) for each
count of e-agents, samples the maestro's and the monitor's CPU time with psutil
while the trial plays, and reads the step timing (|actual - nominal| of every
step) from the results file.

Fifty e-agents as fifty processes (each decoding every state of 51 cars at 20 Hz)
need more CPU than a 2-core machine shared with other work has, which would
starve the very processes being measured; the default counts are therefore 10
and 20 over the bus.  `tools/bench/dubins_sim.py` gives the in-process cost of
the two cores with 50 e-agents.

    .venv/bin/python tools/bench/dubins_realtime.py [--agents 10 20] [--seconds 30]
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))

from common import REPO, ProcessWatch, find_child  # noqa: E402
from realtime import steal_ms  # noqa: E402


def run(tmp: Path, n_agents: int, seconds: int, shape: list[int]) -> dict:
    from fmrc.bus import free_tcp_endpoint

    strategies = ("wander", "blocker", "follower")
    conf = tmp / f"conf-{n_agents}.json"
    conf.write_text(json.dumps({
        "version": 0, "problem_domain": "dubins_traffic",
        "rnd": {"version": 0, "length": 3, "transform": [0, 0, 0], "shape": shape},
        "e-agents": [{"type": f"fmrc/{strategies[i % 3]}", "name": f"a{i}"} for i in range(n_agents)],
        "duration_bounds": [seconds, seconds], "number_trials": 1}))
    results = tmp / f"results-{n_agents}.json"
    argv = [sys.executable, "-m", "fmrc", "run", "dubins-traffic", "--listen", free_tcp_endpoint(),
            "--trialconf", str(conf), "--seed", "1", "--clock", "realtime", "--controller", "reference",
            "--results", str(results)]
    proc = subprocess.Popen(argv, cwd=REPO, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    try:
        maestro = find_child(proc.pid, "dubins-maestro", timeout=120)
        monitor = find_child(proc.pid, "dubins-monitor", timeout=10)
        # the maestro publishes the instance at once and the controller starts within a second
        watches = {"maestro": ProcessWatch(maestro, start_after=3.0), "monitor": ProcessWatch(monitor, start_after=3.0)}
        steal0 = steal_ms()
        time.sleep(max(1.0, seconds - 2.0))
        usage = {k: w.stop() for k, w in watches.items()}
        steal = steal_ms() - steal0
        proc.wait(timeout=seconds + 120)
    finally:
        if proc.poll() is None:
            proc.terminate()
            proc.wait(timeout=30)
    trial = json.loads(results.read_text())["trials"][0]
    return {"e_agents": n_agents, "steps": trial["steps"], "timing": trial.get("step_timing", {}),
            "maestro_cpu": usage["maestro"][0], "monitor_cpu": usage["monitor"][0],
            "maestro_rss": usage["maestro"][1], "steal_ms": steal}


def main() -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("--agents", type=int, nargs="+", default=[10, 20])
    ap.add_argument("--seconds", type=int, default=30)
    ap.add_argument("--shape", type=int, nargs=2, default=[5, 5])
    args = ap.parse_args()
    print(f"# {' '.join(sys.argv)}  (period 0.05 s; CPU as a share of one core)")
    print(f"{'e-agents':>8} {'steps':>6} {'p50 ms':>7} {'p99 ms':>7} {'max ms':>7} {'drift ms':>8} "
          f"{'maestro':>8} {'monitor':>8} {'both':>7} {'maestro RSS MB':>14} {'VM steal ms':>11}")
    with tempfile.TemporaryDirectory() as tmp:
        for n in args.agents:
            r = run(Path(tmp), n, args.seconds, args.shape)
            st = r["timing"]
            both = r["maestro_cpu"] + r["monitor_cpu"]
            print(f"{n:>8} {r['steps']:>6} {st.get('abs_error_ms_p50', float('nan')):>7.3f} "
                  f"{st.get('abs_error_ms_p99', float('nan')):>7.3f} {st.get('abs_error_ms_max', float('nan')):>7.3f} "
                  f"{st.get('drift_ms', float('nan')):>8.3f} {100 * r['maestro_cpu']:>7.1f}% "
                  f"{100 * r['monitor_cpu']:>7.1f}% {100 * both:>6.1f}% {r['maestro_rss'] / 2**20:>14.1f} "
                  f"{r['steal_ms']:>11.0f}", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
