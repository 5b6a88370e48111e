"""Lockstep steps per second, runner and the zenoh+json example controller in separate processes.

Target: >= 2000 steps/s.

    .venv/bin/python tools/bench/lockstep.py
"""

from __future__ import annotations

import sys
import tempfile
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))

from common import chain_instance, run_session  # noqa: E402


def main() -> None:
    print(f"# {' '.join(sys.argv)}")
    print(f"{'n*m':>6} {'controller':>10} {'steps':>7} {'wall s':>7} {'steps/s':>8} {'budget expired':>14}")
    with tempfile.TemporaryDirectory() as tmp:
        for (n, m) in ((3, 1), (10, 10), (100, 10)):
            for controller in ("example", "honest"):
                results, _ = run_session(Path(tmp) / f"{n}x{m}{controller}", [chain_instance(n, m, 0.01)],
                                         duration=60, clock="lockstep", controller=controller)
                t = results["trials"][0]
                print(f"{n * m:>6} {controller:>10} {t['steps']:>7} {t['stepping_wall_time_s']:>7.2f} "
                      f"{t['lockstep_steps_per_s']:>8.0f} {t['step_budget_expired']:>14}")


if __name__ == "__main__":
    main()
