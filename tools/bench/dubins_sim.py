"""Dubins traffic: simulator + monitor step cost with 1, 10, 50 e-agents, and lockstep steps/s.

In-process part: the maestro core steps every car (closed-form unicycle) and
builds every message; the monitor core labels every car, checks lanes and
collisions; the e-agents' policies answer.  The budget of the target (50 e-agents at 20 Hz in real time
using under half a core) is 25 ms of CPU per second, i.e. 25 ms per 20 steps:
1.25 ms per step for both cores, plus what the bus costs.  Bus part: short
`fmrc run dubins-traffic` sessions in lockstep on a 4x4 grid with wander e-agents; their results give
lockstep steps/s (target: >= 1000 with 10 e-agents), psutil every node's CPU.  Each is run the new way
(`--eagents maestro --tracker maestro --monitor maestro`, the defaults: e-agents, tracker and monitor in
the maestro's process) and the old way (`--eagents hosted --tracker separate --monitor separate`: each in
a process of its own), with the
reference controller as ego and with the idle controller (answers (0, 0) at once: the framework's
own cost), in the same invocation; the ratios new / old are printed.  Then the new way once more with the
e-agents only following their lanes (`FREE_POLICIES`, bench only): what the cars cost the framework
without their policies, and the ratio of the rates with and without them; and with the monitor labelling
no state (`UNLABELLED`, bench only): what its labelling costs the rate on the same cores; and with the
monitor alone in a node of its own (`--monitor separate`): what hosting it in the maestro gives.

    .venv/bin/python tools/bench/dubins_sim.py [--steps 400] [--agents 10] [--baseline DIR [--workers 3]]
                                               [--session [--session-seconds 10] [--rounds 2]]
    .venv/bin/python tools/bench/dubins_sim.py --phases [--session-seconds 200] [--baseline DIR] [--rounds 2]

With ``--baseline DIR`` (a checkout of other code) the policies', the maestro's and the monitor's in-process cost is also
measured against DIR's in pairs (`paired_costs`: ``--workers`` processes per checkout on one CPU), and so are the new
way's sessions.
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
from fmrc.domains.dubins_traffic import compiled as loops  # noqa: E402
from fmrc.domains.dubins_traffic import policy_kernels  # noqa: E402
from fmrc.domains.dubins_traffic.eagents_node import EAgentHost  # noqa: E402
from fmrc.domains.dubins_traffic.instance import TrialsConfig  # noqa: E402
from fmrc.domains.dubins_traffic.messages import twist  # noqa: E402
from fmrc.domains.dubins_traffic.monitor import MonitorCore  # noqa: E402
from fmrc.domains.dubins_traffic.protocol import MODEL_STATES, odom_key  # noqa: E402
from fmrc.domains.dubins_traffic.runner import IN_PROCESS, MaestroCore, Mode, Publish  # noqa: E402
from fmrc.domains.dubins_traffic.tracker import TrackerConfig, TrackerCore  # noqa: E402
from fmrc.results import load  # noqa: E402


def conf(n_agents: int) -> TrialsConfig:
    return TrialsConfig.from_dict({
        "version": 0, "problem_domain": "dubins_traffic",
        "rnd": {"version": 0, "length": 3, "transform": [0, 0, 0], "shape": [5, 5]},
        "e-agents": [{"type": "fmrc/wander", "name": f"a{i}"} for i in range(n_agents)],
        "duration_bounds": [1000, 1000], "number_trials": 1})


def step_cost(n_agents: int, steps: int) -> dict:
    core = MaestroCore(conf(n_agents), seed=1, clock="lockstep")
    core.begin(0)
    core.handle_mode(Mode.START, 1)
    monitor = MonitorCore(core.trial.instance, core.trial.cars)
    cmd = twist(0.3, 0.1)
    t_sim = t_mon = t_enc = 0.0
    for _ in range(steps):
        c0 = time.process_time()
        for car in core.trial.cars:
            core.handle_velocity(car, cmd, 0)
        events = core.step(wall_ns=0)
        c1 = time.process_time()
        payloads = [codec.encode(e.msg) for e in events if isinstance(e, Publish)]
        c2 = time.process_time()
        t = core.trial
        monitor.observe(t.last_stamp_ns, t.cars, t.poses, t.u)
        c3 = time.process_time()
        t_sim += c1 - c0
        t_enc += c2 - c1
        t_mon += c3 - c2
    per = lambda v: 1e3 * v / steps
    total = per(t_sim + t_enc + t_mon)
    return {"e_agents": n_agents, "sim_ms": per(t_sim), "encode_ms": per(t_enc), "monitor_ms": per(t_mon),
            "total_ms": total, "core_share_at_20Hz": total * 20 / 1000, "bytes_per_step": sum(map(len, payloads))}


def maestro_cost(n_agents: int, steps: int) -> float:
    """CPU ms per step of what the maestro's process does in lockstep with the e-agents and the
    tracker played by it (``--eagents maestro --tracker maestro``), but the bus: step every car,
    measure for the tracker, encode what is put (the e-agents' odometry is put only while someone
    subscribes: nobody here), play the e-agents, handle their commands and the ego's."""
    owners = {f"a{i}": IN_PROCESS for i in range(n_agents)}
    core = MaestroCore(conf(n_agents), seed=1, clock="lockstep", owners=owners)
    problemjson = next(e.msg.problemjson for e in core.begin(0) if isinstance(e, Publish))
    host, tracker = EAgentHost(problemjson), TrackerCore.for_trial(problemjson, TrackerConfig())
    unread = {odom_key(car) for car in owners}
    _, events = core.handle_mode(Mode.START, 1, sender="bench")
    c0 = time.process_time()
    for _ in range(steps):
        state = next(e.msg for e in events if isinstance(e, Publish) and e.name == MODEL_STATES)
        out = [*tracker.observe_states(state), *(e.msg for e in events if isinstance(e, Publish)
                                                 and e.name not in unread)]
        for msg in out:
            codec.encode(msg)
        core.handle_planar(*host.planar(state), 5, "bench", 5, in_process=True)  # as the maestro's node
        core.handle_velocity("ego", twist(0.0, 0.0), 5, "bench", 5)
        events = core.step(wall_ns=0)
    return 1e3 * (time.process_time() - c0) / steps


def policy_cost(n_agents: int, steps: int, compiled: bool = True) -> float:
    """CPU ms per step of the e-agents' policies (``EAgentHost``, as the maestro plays them), every
    e-agent driving by its policy (ego standing); `compiled` False: numpy's path throughout."""
    core = MaestroCore(conf(n_agents), seed=1, clock="lockstep")
    host = EAgentHost(next(e.msg.problemjson for e in core.begin(0) if isinstance(e, Publish)), compiled=compiled)
    _, events = core.handle_mode(Mode.START, 1)
    spent = 0.0
    for _ in range(steps):
        state = next(e.msg for e in events if isinstance(e, Publish) and e.name == MODEL_STATES)
        c0 = time.process_time()
        names, commands = host.commands(state)
        spent += time.process_time() - c0
        for car, cmd in zip(names, commands, strict=True):
            core.handle_velocity(car, cmd, 0)
        core.handle_velocity("ego", twist(0.0, 0.0), 0)
        events = core.step(wall_ns=0)
    return 1e3 * spent / steps


# A worker of the paired in-process comparison (`paired_costs`): run with PYTHONPATH at one checkout,
# it plays the policies and the maestro's step of the bench's trial, chunk by chunk as told on stdin,
# and prints each chunk's CPU ms; only what both checkouts have (handle_planar or handle_velocities where it exists,
# as that checkout's node does).
_WORKER = r"""
import sys, time
from fmrc.domains.dubins_traffic.eagents_node import EAgentHost
from fmrc.domains.dubins_traffic.instance import TrialsConfig
from fmrc.domains.dubins_traffic.messages import twist
from fmrc.domains.dubins_traffic.monitor import MonitorCore
from fmrc.domains.dubins_traffic.protocol import MODEL_STATES, odom_key
from fmrc.domains.dubins_traffic.runner import IN_PROCESS, MaestroCore, Mode, Publish
from fmrc.domains.dubins_traffic.tracker import TrackerConfig, TrackerCore
from fmrc.bus import codec
import numpy as np
try:  # a checkout with compiled policies: loaded before the first chunk, as its nodes do at start
    from fmrc.domains.dubins_traffic import policy_kernels
    policy_kernels.warm_up()
except ImportError:
    pass
try:  # a checkout with compiled lane locations and unicycle steps: loaded as its nodes do at start
    from fmrc.domains.dubins_traffic import compiled
    compiled.warm_up("locate", "unicycle_step")
except ImportError:
    pass
n = int(sys.argv[1])
conf = TrialsConfig.from_dict({"version": 0, "problem_domain": "dubins_traffic",
    "rnd": {"version": 0, "length": 3, "transform": [0, 0, 0], "shape": [5, 5]},
    "e-agents": [{"type": "fmrc/wander", "name": f"a{i}"} for i in range(n)],
    "duration_bounds": [1000, 1000], "number_trials": 1})
owners = {f"a{i}": IN_PROCESS for i in range(n)}
core = MaestroCore(conf, seed=1, clock="lockstep", owners=owners)
problemjson = next(e.msg.problemjson for e in core.begin(0) if isinstance(e, Publish))
host, tracker = EAgentHost(problemjson), TrackerCore.for_trial(problemjson, TrackerConfig())
unread = {odom_key(car) for car in owners}
_, events = core.handle_mode(Mode.START, 1, sender="bench")
monitor = MonitorCore(core.trial.instance, core.trial.cars)
for line in sys.stdin:
    policy = whole = watch = 0.0
    for _ in range(int(line)):
        c0 = time.process_time()
        state = next(e.msg for e in events if isinstance(e, Publish) and e.name == MODEL_STATES)
        for msg in [*tracker.observe_states(state), *(e.msg for e in events if isinstance(e, Publish)
                                                      and e.name not in unread)]:
            codec.encode(msg)
        c1 = time.process_time()
        planar = hasattr(host, "planar")  # (as that checkout's node: its commands as pairs, or as messages)
        names, commands = host.planar(state) if planar else host.commands(state)
        c2 = time.process_time()
        if planar:
            core.handle_planar(names, commands, 5, "bench", 5, in_process=True)
        elif hasattr(core, "handle_velocities"):
            core.handle_velocities(names, commands, 5, "bench", 5, in_process=True)
        else:
            for car, cmd in zip(names, commands, strict=True):
                core.handle_velocity(car, cmd, 5, "bench", 5, in_process=True)
        core.handle_velocity("ego", twist(0.0, 0.0), 5, "bench", 5)
        events = core.step(wall_ns=0)
        c3 = time.process_time()
        # the monitor's core on the state as its node decodes it
        state = next(e.msg for e in events if isinstance(e, Publish) and e.name == MODEL_STATES)
        monitor.observe(state.header.stamp.to_ns(), list(state.name), np.array([p.xytheta() for p in state.pose]),
                        np.array([tw.linear.x for tw in state.twist]))
        watch += time.process_time() - c3
        policy += c2 - c1
        whole += c3 - c0
    print(1e3 * policy, 1e3 * whole, 1e3 * watch, flush=True)
"""


def paired_costs(trees: dict[str, Path], n_agents: int, steps: int, chunk: int = 20,
                 workers: int = 3) -> dict[str, list[tuple[float, float, float]]]:
    """CPU ms per step of the e-agents' policies, of the maestro's whole step (as `maestro_cost`) and of
    the monitor's core on each state for the code of each checkout, per worker: `workers` processes per
    checkout play the same trial (the same states to the bit), all taking turns every `chunk` steps, so
    that all see the same load of a shared machine, and all on one CPU: the two CPUs of this machine
    differ in speed by up to 15 % at a time, and workers left to the scheduler had two checkouts of the
    same code measure 0.83-1.09 apart (pinned: 0.99-1.03)."""
    cpu = max(os.sched_getaffinity(0))
    procs = {(name, k): subprocess.Popen([sys.executable, "-c", _WORKER, str(n_agents)], cwd=tree, text=True,
                                         env={**os.environ, "PYTHONPATH": str(tree)}, stdin=subprocess.PIPE,
                                         stdout=subprocess.PIPE, preexec_fn=lambda: os.sched_setaffinity(0, {cpu}))
             for k in range(workers) for name, tree in trees.items()}
    sums = {key: [0.0, 0.0, 0.0] for key in procs}
    try:
        for done in range(0, steps, chunk):
            for key, proc in procs.items():
                proc.stdin.write(f"{min(chunk, steps - done)}\n")
                proc.stdin.flush()
                for k, v in enumerate(map(float, proc.stdout.readline().split())):
                    sums[key][k] += v
    finally:
        for proc in procs.values():
            proc.stdin.close()
            proc.wait(timeout=30)
    out: dict[str, list[tuple[float, float, float]]] = {name: [] for name in trees}
    for (name, _), (p, w, m) in sums.items():
        out[name].append((p / steps, w / steps, m / steps))
    return out


NODES = ("dubins-maestro", "dubins-eagents", "dubins-eagent", "dubins-monitor", "dubins-tracker", "controllers",
         "router")
# (--eagents, --tracker, --monitor; None: fmrc run's default, the maestro)
WAYS = {"new": ("maestro", "maestro", None), "old": ("hosted", "separate", "separate")}


def _node_name(cmdline: list[str]) -> str:
    word = next((w for w in cmdline if w in NODES or "controllers" in w), "fmrc run")
    return "controller" if "controllers" in word else word


# `session(free_policies=True)`: the maestro's e-agents only follow their lanes (no look-ahead, no
# "don't block the box", no stops: they drive through each other), so that the session measures
# what 10 cars cost the framework itself (states, tracker, monitor, stepping) without their policies
FREE_POLICIES = """
import sys
if "dubins-maestro" in sys.argv:
    from fmrc.domains.dubins_traffic import eagents_node
    from fmrc.domains.dubins_traffic.messages import twist

    def commands(self, msg):
        agents = [a for a in self.agents if a.name in msg.name] if not msg.last else []
        if not agents:
            return [], []
        t, row = msg.header.stamp.to_seconds(), {name: k for k, name in enumerate(msg.name)}
        poses = [p.xytheta() for p in msg.pose]
        out = []
        for a in agents:
            pose = poses[row[a.name]]
            a._prepare(t, msg.name, poses, row[a.name], -1, pose)
            out.append(twist(*a.driver.steer(pose, a.driver.cruise, advanced=True)))
        return [a.name for a in agents], out

    eagents_node.EAgentHost.commands = commands
"""

# `session(unlabelled=True)`: the monitor's core labels a trial's first state and then gives that
# state's labels for every other (bench only: its report is wrong), so that the session measures
# what the monitor's labelling, on the same 2 cores, costs the lockstep rate
UNLABELLED = """
import sys
if "dubins-monitor" in sys.argv or "dubins-maestro" in sys.argv:  # (wherever the monitor runs)
    from fmrc.domains.dubins_traffic import monitor

    _observe = monitor.MonitorCore.observe

    def observe(self, stamp_ns, names, poses, speeds):
        if not hasattr(self, "_bench_first"):
            self._bench_first = _observe(self, stamp_ns, names, poses, speeds)
        return self._bench_first

    monitor.MonitorCore.observe = observe
"""


# `--phases`: timestamps (one monotonic clock for every process) of each lockstep state's round trip,
# taken in the maestro (the ego's odometry put, the ego's command handed to the node) and in the
# controller (the odometry handed to the SDK's code, the driver's start, its command put), written
# as JSON to $FMRC_BENCH_PHASES/<node>.json; the same method names in this checkout and the code before
PHASES = r"""
import atexit, json, os, sys, threading, time
_cmd = open("/proc/self/cmdline").read().replace("\0", " ")
_out = os.environ.get("FMRC_BENCH_PHASES")
_pc = time.perf_counter_ns
if _out and "dubins-maestro" in _cmd:
    from fmrc import runner_shell as _rs
    from fmrc.domains.dubins_traffic import node as _node
    _rec, _cur = {}, [None]
    _put = _rs.RunnerShell._put
    def _put_timed(self, name, msg, _o=_put):
        _o(self, name, msg)
        if name == "ego/odom":
            _cur[0] = msg.header.stamp.to_ns()
            _rec[_cur[0]] = {"odom_out": _pc()}
    _rs.RunnerShell._put = _put_timed
    _vel = _node.MaestroNode._on_velocity
    def _vel_timed(self, car, msg, *rest, _o=_vel):
        if car == "ego" and _cur[0] in _rec:
            _rec[_cur[0]].setdefault("command_in", _pc())
        _o(self, car, msg, *rest)
    _node.MaestroNode._on_velocity = _vel_timed
    _ea = getattr(_node.MaestroNode, "_answer_for_eagents", None)
    if _ea is not None:  # the e-agents played in the maestro's process (--eagents maestro)
        def _ea_timed(self, msg, _o=_ea):
            _o(self, msg)
            if _cur[0] in _rec:
                _rec[_cur[0]]["eagents_done"] = _pc()
        _node.MaestroNode._answer_for_eagents = _ea_timed
    atexit.register(lambda: json.dump(_rec, open(os.path.join(_out, "maestro.json"), "w")))
if _out and "controllers" in _cmd:
    from fmrc.domains.dubins_traffic import client as _client
    _rec = {}
    _odom = _client.DubinsClient._on_odom
    def _odom_timed(self, msg, _o=_odom):
        _rec.setdefault(msg.header.stamp.to_ns(), {})["pose_in"] = _pc()
        _o(self, msg)
    _client.DubinsClient._on_odom = _odom_timed
    _act = _client.DubinsClient._act_on_pose
    def _act_timed(self, msg, _o=_act):
        r = _rec.setdefault(msg.header.stamp.to_ns(), {})
        r["driver_start"] = _pc()
        _o(self, msg)
        r["command_out"] = _pc()
    _client.DubinsClient._act_on_pose = _act_timed
    def _dump():  # the controller is stopped, not ended: written every second
        while True:
            time.sleep(1.0)
            tmp = os.path.join(_out, "controller.tmp")
            json.dump(dict(_rec), open(tmp, "w"))
            os.replace(tmp, os.path.join(_out, "controller.json"))
    threading.Thread(target=_dump, daemon=True).start()
"""


def phases(tree: Path, seconds: int, n_agents: int, controller: str) -> dict[str, float]:
    """Median µs of each part of a lockstep state's round trip in one session of `tree` (PHASES)."""
    import statistics

    with tempfile.TemporaryDirectory() as out:
        os.environ["FMRC_BENCH_PHASES"] = out
        try:
            got = session(n_agents, seconds, controller=controller, tree=tree, site=PHASES)
        finally:
            del os.environ["FMRC_BENCH_PHASES"]
        time.sleep(1.5)  # the controller's last write
        maestro = json.loads((Path(out) / "maestro.json").read_text())
        ctl = json.loads((Path(out) / "controller.json").read_text())
    stamps = sorted((k for k in maestro if k in ctl), key=int)[200:-50]  # (start-up and the end left out)
    following = dict(zip(stamps, stamps[1:], strict=False))
    # the next state's odometry out, under this state's stamp: the step its command completes
    rows = [{**maestro[k], **ctl[k], **({"next_odom_out": maestro[following[k]]["odom_out"]} if k in following else {})}
            for k in stamps]
    parts = {"odometry out -> handed to the SDK": ("odom_out", "pose_in"),
             "handed to the SDK -> the driver starts": ("pose_in", "driver_start"),
             "the driver starts -> its command is put": ("driver_start", "command_out"),
             "command put -> handed to the maestro's node": ("command_out", "command_in"),
             "odometry out -> command in (the round trip)": ("odom_out", "command_in"),
             "odometry out -> the e-agents' commands handled (in the maestro's process)": ("odom_out", "eagents_done"),
             "command in -> the next state's odometry out (the step)": ("command_in", "next_odom_out")}
    out_ = {name: statistics.median(spans) for name, (a, b) in parts.items()
            if (spans := [(r[b] - r[a]) / 1e3 for r in rows if a in r and b in r])}
    out_["steps/s"] = got["lockstep_steps_per_s"] or 0.0
    return out_


def session(n_agents: int, seconds: int, eagents: str = "maestro", tracker: str = "maestro",
            controller: str = "reference", tree: Path = REPO, free_policies: bool = False, site: str = "",
            unlabelled: bool = False, monitor: str | None = None) -> dict:
    """One lockstep session of the code in `tree`; its steps/s and every node's CPU seconds (polled
    until it ends; the e-agents' processes summed).  `free_policies`: see FREE_POLICIES; `unlabelled`:
    see UNLABELLED; `site`: other bench-only code every node runs first (its sitecustomize, e.g. PHASES)."""
    import psutil

    with tempfile.TemporaryDirectory() as tmp:
        path = str(tree)
        site = (FREE_POLICIES if free_policies else "") + (UNLABELLED if unlabelled else "") + site
        if site:
            (Path(tmp) / "sitecustomize.py").write_text(site)
            path = f"{tmp}{os.pathsep}{tree}"
        cfg = Path(tmp) / "conf.json"
        cfg.write_text(json.dumps({
            "version": 0, "problem_domain": "dubins_traffic",
            "rnd": {"version": 0, "length": 3, "transform": [0, 0, 0], "shape": [4, 4]},
            "e-agents": [{"type": "fmrc/wander", "name": f"a{i}"} for i in range(n_agents)],
            "duration_bounds": [seconds, seconds], "number_trials": 1}))
        results = Path(tmp) / "r.json"
        from fmrc.bus import free_tcp_endpoint

        proc = subprocess.Popen([sys.executable, "-m", "fmrc", "run", "dubins-traffic", "--listen", free_tcp_endpoint(),
                                 "--trialconf", str(cfg), "--seed", "1", "--clock", "lockstep", "--results",
                                 str(results), "--eagents", eagents, "--tracker", tracker, "--controller", controller,
                                 *(["--monitor", monitor] if monitor else [])],
                                cwd=tree, env={**os.environ, "PYTHONPATH": path},
                                stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
        cpu: dict[int, tuple[str, float]] = {}
        root = psutil.Process(proc.pid)
        while proc.poll() is None:
            for p in [root, *root.children(recursive=True)]:
                try:
                    t = p.cpu_times()
                    # a node keeps the name it was first seen with: an exiting one's command line reads empty
                    seen = cpu.get(p.pid, ("fmrc run", 0.0))[0]
                    name = seen if seen != "fmrc run" or p.pid == proc.pid else _node_name(p.cmdline())
                    cpu[p.pid] = (name, t.user + t.system)
                except psutil.Error:
                    pass
            time.sleep(0.1)
        trial = load(results)["trials"][0] if results.exists() else {}
        nodes: dict[str, float] = {}
        for name, c in cpu.values():
            nodes[name] = nodes.get(name, 0.0) + c
        return {"e_agents": n_agents, "eagents": eagents, "tracker": tracker, "steps": trial.get("steps", 0),
                "lockstep_steps_per_s": trial.get("lockstep_steps_per_s"),
                "budget_expired": trial.get("step_budget_expired"), "cpu_s": nodes}


def marginal_cpu_ms(short: dict, long: dict) -> dict[str, float]:
    """CPU ms per step of each node between a short and a long session (start-up cancels out)."""
    steps = long["steps"] - short["steps"]
    return {k: 1e3 * (v - short["cpu_s"].get(k, 0.0)) / steps for k, v in long["cpu_s"].items()} if steps > 0 else {}


def main() -> int:
    p = argparse.ArgumentParser()
    p.add_argument("--steps", type=int, default=400)
    p.add_argument("--session", action="store_true", help="also run short lockstep sessions over the bus")
    p.add_argument("--session-seconds", type=int, default=10,
                   help="simulated seconds of the short session (the long one: 3x)")
    p.add_argument("--rounds", type=int, default=2, help="rounds of the sessions against --baseline")
    p.add_argument("--agents", type=int, default=10, help="e-agents of the sessions and of the paired comparison")
    p.add_argument("--workers", type=int, default=3, help="processes per checkout of the paired comparison")
    p.add_argument("--baseline", type=Path, help="also measure in process, and run the new way's sessions, with "
                   "the code of this checkout (e.g. `git worktree add /tmp/base HEAD~1`), interleaved, and print "
                   "this / baseline")
    p.add_argument("--phases", action="store_true", help="only time the parts of each state's round trip in "
                   "lockstep sessions of --session-seconds (idle ego; this checkout and --baseline, alternating, "
                   "--rounds rounds) and print their medians")
    args = p.parse_args()
    if args.phases:
        trees = [("this", REPO)] + ([("baseline", args.baseline.resolve())] if args.baseline is not None else [])
        print(f"the parts of a lockstep state's round trip, idle ego, {args.agents} e-agents, "
              f"{args.session_seconds} s simulated a session (medians, µs):")
        for r in range(args.rounds):
            for name, tree in trees if r % 2 == 0 else trees[::-1]:
                got = phases(tree, args.session_seconds, args.agents, "idle")
                print(f"  {name:8s} {got.pop('steps/s'):6.0f} steps/s; "
                      + "; ".join(f"{k} {v:.0f}" for k, v in got.items()), flush=True)
        return 0
    compiled = policy_kernels.warm_up()  # (its loading is not a step's cost)
    loops.warm_up("locate", "unicycle_step")  # (as the monitor's and the maestro's nodes do when they start)
    print("in-process step cost (CPU ms per step; share of one core at 20 Hz):")
    for n in (1, 10, 50):
        r = step_cost(n, args.steps)
        policies = policy_cost(n, args.steps)
        baseline = (f" (numpy's path: {(numpy_path := policy_cost(n, args.steps, compiled=False)):.3f}, compiled / "
                    f"numpy = {policies / numpy_path:.2f})") if compiled else " (numba not importable: numpy's path)"
        print(f"  {n:2d} e-agents: sim {r['sim_ms']:.3f} + encode {r['encode_ms']:.3f} + monitor {r['monitor_ms']:.3f}"
              f" = {r['total_ms']:.3f} ms/step -> {100 * r['core_share_at_20Hz']:.1f} % of a core; "
              f"{r['bytes_per_step']} bytes/step; e-agents' policies {policies:.3f} ms/step{baseline}; "
              f"the maestro's whole step (--eagents maestro --tracker maestro, no bus) {maestro_cost(n, args.steps):.3f}"
              f" ms/step")
    if args.baseline is not None:
        got = paired_costs({"baseline": args.baseline.resolve(), "this": REPO}, args.agents, args.steps,
                           workers=args.workers)
        mean = {name: [sum(col) / len(col) for col in zip(*rows, strict=True)] for name, rows in got.items()}
        spread = {name: [f"{min(col):.3f}-{max(col):.3f}" for col in zip(*rows, strict=True)]
                  for name, rows in got.items()}
        (p0, w0, m0), (p1, w1, m1) = mean["baseline"], mean["this"]
        print(f"in process, this checkout against {args.baseline} (paired: {args.workers} workers each on one CPU, "
              f"taking turns every 20 steps; {args.agents} e-agents, {args.steps} steps; means, each worker's range "
              f"in brackets): "
              f"e-agents' policies {p1:.3f} [{spread['this'][0]}] / {p0:.3f} [{spread['baseline'][0]}] ms/step = "
              f"{p1 / p0:.2f}; the maestro's whole step {w1:.3f} [{spread['this'][1]}] / {w0:.3f} "
              f"[{spread['baseline'][1]}] ms/step = {w1 / w0:.2f}; the monitor's core {m1:.3f} / {m0:.3f} ms/state = "
              f"{m1 / m0:.2f}; load average {os.getloadavg()[0]:.1f}", flush=True)
    if args.session:
        print(f"lockstep sessions over the bus ({args.session_seconds} s and {3 * args.session_seconds} s simulated "
              f"each, {args.agents} e-agents); new: --eagents maestro --tracker maestro --monitor maestro, old: "
              f"--eagents hosted --tracker separate --monitor separate; CPU ms per step is the long session's minus "
              f"the short one's:")
        rates = {}
        for controller in ("reference", "idle"):
            for way, (eagents, tracker, monitor) in WAYS.items():
                short = session(args.agents, args.session_seconds, eagents, tracker, controller, monitor=monitor)
                long = session(args.agents, 3 * args.session_seconds, eagents, tracker, controller, monitor=monitor)
                rates[controller, way] = long["lockstep_steps_per_s"] or 0.0
                cpu = marginal_cpu_ms(short, long)
                print(f"  ego {controller:9s} {way}: {rates[controller, way]:6.0f} steps/s ({long['steps']} steps, "
                      f"{long['budget_expired']} budgets expired); CPU ms/step "
                      + ", ".join(f"{k} {v:.2f}" for k, v in sorted(cpu.items(), key=lambda kv: -kv[1]))
                      + f"; total {sum(cpu.values()):.2f}; load average {os.getloadavg()[0]:.1f}", flush=True)
        for controller in ("reference", "idle"):
            print(f"  ego {controller}: new / old = {rates[controller, 'new'] / max(rates[controller, 'old'], 1e-9):.2f}"
                  f" (target with 10 e-agents: >= 1000 steps/s)")
        # the same new-way sessions with the policies taken out (what the cars cost the framework), and
        # with the monitor labelling no state (what its labelling costs the rate on these cores)
        swaps = [(controller, "e-agents only following their lanes (no policy)", "their policies",
                  dict(free_policies=True)) for controller in ("idle", "reference")]
        swaps.append(("idle", "the monitor labelling no state (bench only)", "its labelling", dict(unlabelled=True)))
        swaps += [(controller, "the monitor a node of its own (--monitor separate)", "it in the maestro",
                   dict(monitor="separate")) for controller in ("idle", "reference")]
        for controller, what, with_, swap in swaps:
            short = session(args.agents, args.session_seconds, controller=controller, **swap)
            long = session(args.agents, 3 * args.session_seconds, controller=controller, **swap)
            rate = long["lockstep_steps_per_s"] or 0.0
            cpu = marginal_cpu_ms(short, long)
            print(f"  ego {controller:9s} new, {what}: {rate:6.0f} steps/s; with {with_} / without = "
                  f"{rates[controller, 'new'] / max(rate, 1e-9):.2f}; CPU ms/step "
                  + ", ".join(f"{k} {v:.2f}" for k, v in sorted(cpu.items(), key=lambda kv: -kv[1]))
                  + f"; total {sum(cpu.values()):.2f}; load average {os.getloadavg()[0]:.1f}", flush=True)
        if args.baseline is not None:
            print(f"the new way, this checkout against {args.baseline} ({args.rounds} rounds, the order of the two "
                  f"checkouts alternating from round to round):")
            trees = (("baseline", args.baseline.resolve()), ("this", REPO))
            for controller in ("reference", "idle"):
                got: dict[str, list[float]] = {"baseline": [], "this": []}
                for r in range(args.rounds):
                    for name, tree in trees if r % 2 == 0 else trees[::-1]:
                        short = session(args.agents, args.session_seconds, controller=controller, tree=tree)
                        long = session(args.agents, 3 * args.session_seconds, controller=controller, tree=tree)
                        got[name].append(long["lockstep_steps_per_s"] or 0.0)
                        cpu = marginal_cpu_ms(short, long)
                        print(f"  ego {controller:9s} {name:8s}: {got[name][-1]:6.0f} steps/s; CPU ms/step "
                              + ", ".join(f"{k} {v:.2f}" for k, v in sorted(cpu.items(), key=lambda kv: -kv[1]))
                              + f"; total {sum(cpu.values()):.2f}; load average {os.getloadavg()[0]:.1f}", flush=True)
                mean = {name: sum(v) / len(v) for name, v in got.items()}
                print(f"  ego {controller}: mean {mean['this']:.0f} / {mean['baseline']:.0f} steps/s, this / baseline = "
                      f"{mean['this'] / max(mean['baseline'], 1e-9):.2f}")
        print(f"  load average during the sessions: {os.getloadavg()[0]:.1f} on {os.cpu_count()} cores")
    return 0


if __name__ == "__main__":
    sys.exit(main())
