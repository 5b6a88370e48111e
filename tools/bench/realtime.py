"""Real-time step timing of the runner, with the zenoh+json example controller answering each state.

For periods 0.01 s and 0.05 s and n·m of 3, 100 and 1000: |actual - nominal| step
time p50, p99 and max, and the drift of the last step, over a trial of
--seconds; plus the runner's CPU share of one core and peak memory.  Targets:
p99 <= 0.5 ms, max <= 5 ms, drift < one period; the reference measured on this
kind of machine: p99 1.08 ms, max 70.7 ms, drift 52 ms, 3.2 % CPU, 12 MB.

    .venv/bin/python tools/bench/realtime.py --seconds 60
"""

from __future__ import annotations

import argparse
import os
import sys
import tempfile
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))

from common import chain_instance, run_session  # noqa: E402


def steal_ms() -> float:
    """CPU time the hypervisor took from this virtual machine so far (/proc/stat), in ms: a step
    can be late by however long the whole VM was descheduled, whatever the runner does."""
    try:
        fields = open("/proc/stat").readline().split()
        return int(fields[8]) * 1000 / os.sysconf("SC_CLK_TCK")
    except (OSError, IndexError, ValueError):
        return float("nan")


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--seconds", type=int, default=60)
    ap.add_argument("--periods", type=float, nargs="+", default=[0.01, 0.05])
    ap.add_argument("--sizes", type=str, nargs="+", default=["3x1", "10x10", "100x10"], help="n x m")
    args = ap.parse_args()
    print(f"# {' '.join(sys.argv)}")
    print(f"{'period':>6} {'n*m':>5} {'steps':>6} {'p50 ms':>7} {'p99 ms':>7} {'max ms':>7} {'drift ms':>8} "
          f"{'runner CPU':>10} {'peak RSS MB':>11} {'worst step':>10} {'VM steal ms':>11}")
    with tempfile.TemporaryDirectory() as tmp:
        for period in args.periods:
            for size in args.sizes:
                n, m = (int(v) for v in size.split("x"))
                steal0 = steal_ms()
                results, (cpu, rss) = run_session(Path(tmp) / f"{period}-{size}", [chain_instance(n, m, period)],
                                                  duration=args.seconds, clock="realtime", watch_runner=True)
                t = results["trials"][0]
                st = t["step_timing"]
                print(f"{period:>6} {n * m:>5} {st['steps']:>6} {st['abs_error_ms_p50']:>7.3f} "
                      f"{st['abs_error_ms_p99']:>7.3f} {st['abs_error_ms_max']:>7.3f} {st['drift_ms']:>8.3f} "
                      f"{cpu * 100:>9.1f}% {rss / 2**20:>11.1f} {st.get('worst_step', '-'):>10} "
                      f"{steal_ms() - steal0:>11.0f}", flush=True)


if __name__ == "__main__":
    main()
