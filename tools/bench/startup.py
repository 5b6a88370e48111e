"""Start-up of fmrc's processes: this checkout against a baseline checkout (e.g. the commit before a
change, made with `git worktree add /tmp/base HEAD~1`), run interleaved in the same invocation.

Figures, each the median of --runs:
- CPU seconds (user + sys) of `python -m fmrc ARGS --help` for a node, the runner and the router
  (CPU rather than wall time: it is what a loaded machine, a CI runner of 2 cores, pays);
- wall seconds from spawning `fmrc node dubins-monitor` to its liveliness token on a router.

    python tools/bench/startup.py --baseline /tmp/base [--runs 10]
"""

from __future__ import annotations

import argparse
import os
import resource
import statistics
import subprocess
import sys
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(REPO))

from fmrc.bus import Bus, BusConfig, free_tcp_endpoint, wait_for_endpoint  # noqa: E402
from fmrc.launch import stop_process  # noqa: E402

COMMANDS = (["node", "dubins-monitor", "--help"], ["node", "dynamaestro", "--help"], ["router", "--help"])


def _env(tree: Path) -> dict[str, str]:
    # with cwd=tree too: `python -m` puts the working directory before PYTHONPATH
    return dict(os.environ, PYTHONPATH=str(tree))


def cpu_seconds(tree: Path, args: list[str]) -> float:
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    subprocess.run([sys.executable, "-m", "fmrc", *args], env=_env(tree), cwd=tree, stdout=subprocess.DEVNULL,
                   check=True)
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    return after.ru_utime - before.ru_utime + after.ru_stime - before.ru_stime


def seconds_to_liveliness(tree: Path, endpoint: str, bus: Bus) -> float:
    started = time.perf_counter()
    proc = subprocess.Popen([sys.executable, "-m", "fmrc", "node", "dubins-monitor", "--connect", endpoint],
                            env=_env(tree), cwd=tree, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    try:
        own = f"dubins_traffic_monitor/{proc.pid}@"
        while not any(n.startswith(own) for n in bus.alive_nodes(timeout=0.2)):
            if time.perf_counter() - started > 60:
                raise RuntimeError("the node did not come up within 60 s")
            time.sleep(0.005)
        return time.perf_counter() - started
    finally:
        stop_process(proc)


def compare(label: str, measure, trees: dict[str, Path], runs: int) -> None:
    figures: dict[str, list[float]] = {name: [] for name in trees}
    for _ in range(runs):
        for name, tree in trees.items():  # interleaved: both see the same machine load
            figures[name].append(measure(tree))
    base, this = (statistics.median(figures[n]) for n in ("baseline", "this"))
    print(f"{label:44s} baseline {base:.3f} s  this {this:.3f} s  ratio {this / base:.2f}")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--baseline", type=Path, required=True, help="checkout of the code to compare with")
    ap.add_argument("--runs", type=int, default=10)
    args = ap.parse_args()
    trees = {"baseline": args.baseline.resolve(), "this": REPO}
    for command in COMMANDS:
        compare(f"CPU of fmrc {' '.join(command)}", lambda tree, c=command: cpu_seconds(tree, c), trees, args.runs)
    endpoint = free_tcp_endpoint()
    router = subprocess.Popen([sys.executable, "-m", "fmrc", "router", "--listen", endpoint], env=_env(REPO),
                              stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    try:
        if not wait_for_endpoint(endpoint, timeout=30):
            raise RuntimeError(f"the router did not come up on {endpoint}")
        with Bus(BusConfig(connect=[endpoint]), "bench_startup") as bus:
            compare("wall, spawn -> liveliness of dubins-monitor", lambda tree: seconds_to_liveliness(tree, endpoint, bus),
                    trees, args.runs)
    finally:
        stop_process(router)


if __name__ == "__main__":
    main()
