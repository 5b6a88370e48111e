"""How many teams fit on one machine: `fmrc run integrator-chains --teams t1,...,tN` for growing N.

Every team plays the same instances, each with its own runner and its bundled controller (all on this
machine, so the figures are a floor: on a real competition the controllers run elsewhere).  Two clocks:

- lockstep: steps per second of each team's runner (mean over teams), and the whole session's trials
  per second, against N = 1 measured in the same invocation;
- realtime: step timing |actual - nominal| (ms): the median of the trials' p50, the worst p99 and
  max over every team's trials: a team fits as long as the runners still keep their periods
  (targets: p99 <= 0.5 ms, max <= 5 ms, the real-time bench's).

With --secure the session runs over TLS with authentication and access control (`fmrc secure init`),
as a competition would.

    .venv/bin/python tools/bench/teams.py --teams 1,2,4,8 [--secure] [--trials 3]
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

from common import REPO, chain_instance  # noqa: E402


def session(tmp: Path, teams: int, clock: str, trials: int, duration: int, controller: str,
            secure: bool) -> tuple[float, list[dict]]:
    """One session of ``teams`` teams; (wall seconds, every team's trial records)."""
    from fmrc.bus import free_tcp_endpoint

    tmp.mkdir(parents=True, exist_ok=True)
    names = [f"t{i + 1}" for i in range(teams)]
    inst, conf = tmp / "instances.json", tmp / "conf.json"
    inst.write_text(json.dumps([chain_instance(3, 2, 0.01)] * trials))
    conf.write_text(json.dumps({"version": 0, "duration_bounds": [duration, duration]}))
    argv = [sys.executable, "-m", "fmrc", "run", "integrator-chains", "--teams", ",".join(names),
            "--instances", str(inst), "--trialconf", str(conf), "--clock", clock, "--controller", controller,
            "--results", str(tmp / "r.json"), "--seed", "1"]
    if secure:
        endpoint = "tls/" + free_tcp_endpoint().split("/", 1)[1]
        subprocess.run([sys.executable, "-m", "fmrc", "secure", "init", "--teams", ",".join(names), "--endpoint",
                        endpoint, "--out", str(tmp / "secure")], check=True, cwd=REPO, stdout=subprocess.DEVNULL)
        argv += ["--secure", str(tmp / "secure")]
    else:
        argv += ["--listen", free_tcp_endpoint()]
    began = time.monotonic()
    run = subprocess.run(argv, cwd=REPO, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True, timeout=1800)
    wall = time.monotonic() - began
    if run.returncode != 0:
        raise SystemExit(f"the session of {teams} teams failed (code {run.returncode}): {run.stderr[-2000:]}")
    records = []
    for name in names:
        path = tmp / f"r.{name}.json"
        records += json.loads(path.read_text())["trials"] if path.exists() else []
    return wall, records


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--teams", default="1,2,4,8", help="numbers of teams to try (comma-separated)")
    p.add_argument("--trials", type=int, default=3, help="trials per team")
    p.add_argument("--duration", type=int, default=5, help="trial duration, simulated seconds")
    p.add_argument("--controller", default="example", help="the bundled controller every team plays")
    p.add_argument("--secure", action="store_true", help="TLS, authentication and access control")
    p.add_argument("--clocks", default="lockstep,realtime")
    args = p.parse_args()
    counts = [int(n) for n in args.teams.split(",")]
    print(f"# {' '.join(sys.argv)}")
    print(f"{'clock':>8} {'teams':>5} {'trials':>6} {'wall s':>7} {'trials/s':>8} {'x N=1':>6} "
          f"{'steps/s/team':>12} {'x N=1':>6} {'p50 ms':>7} {'p99 ms':>7} {'max ms':>7} {'lost':>4}")
    with tempfile.TemporaryDirectory() as tmp:
        for clock in args.clocks.split(","):
            base_rate = base_steps = None
            for n in counts:
                wall, records = session(Path(tmp) / f"{clock}{n}", n, clock, args.trials, args.duration,
                                        args.controller, args.secure)
                rate = len(records) / wall
                base_rate = base_rate or rate
                steps = [r["lockstep_steps_per_s"] for r in records if "lockstep_steps_per_s" in r]
                mean_steps = sum(steps) / len(steps) if steps else float("nan")
                base_steps = base_steps or mean_steps
                timing = [r["step_timing"] for r in records if "step_timing" in r]
                p50 = sorted(t["abs_error_ms_p50"] for t in timing)[len(timing) // 2] if timing else float("nan")
                p99 = max((t["abs_error_ms_p99"] for t in timing), default=float("nan"))
                worst = max((t["abs_error_ms_max"] for t in timing), default=float("nan"))
                lost = sum(r["end_reason"] == "controller_lost" for r in records)
                print(f"{clock:>8} {n:>5} {len(records):>6} {wall:>7.1f} {rate:>8.3f} {rate / base_rate:>6.2f} "
                      f"{mean_steps:>12.0f} {mean_steps / base_steps:>6.2f} {p50:>7.3f} {p99:>7.2f} {worst:>7.2f} {lost:>4}",
                      flush=True)


if __name__ == "__main__":
    main()
