"""The hosted e-agents' commands and the monitor's labels are exactly those recorded: seeded dense
trials (mixed strategies, rule breakers, with and without all-way stops) played in-process through
``EAgentHost`` as the maestro plays them, every command and every state's labels and infractions
compared with a recording made with the code before the policies were batched across cars and the
monitor's per-state work was cut (``tests/samples/dubins_traffic-eagents-commands.json``;
re-record only for a deliberate change of behaviour: ``python -m tests.dubins_traffic.test_eagents_commands``).
The per-car path (``EAgent.act``, one policy at a time with its own trackers) is kept as the
reference and compared too."""

from __future__ import annotations

import hashlib
import json
import struct
import sys
from pathlib import Path

import msgspec
import numpy as np
import pytest

from fmrc.domains.dubins_traffic import compiled as loops
from fmrc.domains.dubins_traffic import policy_kernels
from fmrc.domains.dubins_traffic.eagents import EAgent, agent_seed
from fmrc.domains.dubins_traffic.eagents_node import EAgentHost
from fmrc.domains.dubins_traffic.instance import TrialsConfig
from fmrc.domains.dubins_traffic.messages import ModelStates, twist
from fmrc.domains.dubins_traffic.monitor import MonitorCore
from fmrc.domains.dubins_traffic.protocol import INSTANCE, MODEL_STATES
from fmrc.domains.dubins_traffic.runner import MaestroCore, Mode, Publish

RECORDING = Path(__file__).resolve().parents[1] / "samples" / "dubins_traffic-eagents-commands.json"
STEPS = 300
STRATEGIES = ("wander", "blocker", "follower")


def dense_conf(all_way_stop: bool) -> TrialsConfig:
    """Ten e-agents of every strategy on a 4x4 grid, some breaking the rules."""
    return TrialsConfig.from_dict({
        "version": 0, "problem_domain": "dubins_traffic",
        "rnd": {"version": 0, "length": 3, "transform": [0.5, -1, 0.4], "shape": [4, 4]},
        "e-agents": [{"type": f"fmrc/{STRATEGIES[i % 3]}", "name": f"a{i}",
                      "params": {"rule_breaking": 0.5} if i % 4 == 1 else {}} for i in range(10)],
        "duration_bounds": [1000, 1000], "number_trials": 1, "all_way_stop": all_way_stop})


def state_commands(state: ModelStates, agents: list[EAgent] | None, host: EAgentHost) -> tuple[list[str], list]:
    """The e-agents' commands answering `state`: each agent's own `act` (``agents``), else the
    host's batch (`act_all`)."""
    if agents is None:
        return host.commands(state)
    poses = np.array([p.xytheta() for p in state.pose])
    speeds = np.array([tw.linear.x for tw in state.twist])
    t = state.header.stamp.to_seconds()
    return [a.name for a in agents], [twist(*a.act(t, state.name, poses, speeds)) for a in agents]


def command_bytes(names: list[str], commands: list) -> bytes:
    """The names and every (u, omega), bit for bit, as the digests read them."""
    values = [v for c in commands for v in (c.linear.x, c.angular.z)]
    return ",".join(names).encode() + struct.pack(f"<{len(values)}d", *values)


def digest(data: bytes) -> str:
    return hashlib.sha256(data).hexdigest()[:16]


def play(all_way_stop: bool, per_car: bool) -> tuple[list[str], list[str]]:
    """Per step, the digest of every e-agent's command (exact bits), and of the monitor's labels and
    infractions of each state; the ego circles slowly.  ``per_car``: each e-agent's own
    ``EAgent.act`` instead of the host."""
    core = MaestroCore(dense_conf(all_way_stop), seed=3, clock="lockstep")
    problemjson = next(e.msg.problemjson for e in core.begin(0) if isinstance(e, Publish) and e.name == INSTANCE)
    host = EAgentHost(problemjson)
    inst = core.trial.instance
    agents = [EAgent(a.name, inst, a.strategy, a.params, agent_seed(a.name, problemjson)) for a in inst.e_agents]
    monitor = MonitorCore(inst)
    _, events = core.handle_mode(Mode.START, 1)
    digests, labels = [], []
    for _ in range(STEPS):
        state: ModelStates = next(e.msg for e in events if isinstance(e, Publish) and e.name == MODEL_STATES)
        seen = monitor.observe(state.header.stamp.to_ns(), list(state.name),
                               np.array([p.xytheta() for p in state.pose]), np.array([tw.linear.x for tw in state.twist]))
        labels.append(digest(msgspec.json.encode(seen)))
        names, commands = state_commands(state, agents if per_car else None, host)
        digests.append(digest(command_bytes(names, commands)))
        for car, cmd in zip(names, commands, strict=True):
            core.handle_velocity(car, cmd, 0)
        core.handle_velocity("ego", twist(0.2, 0.3), 0)
        events = core.step(wall_ns=0)
    return digests, labels


def recorded() -> dict:
    return json.loads(RECORDING.read_text())


def first_difference(got: list[str], want: list[str]) -> int | None:
    return next((k for k, (a, b) in enumerate(zip(got, want, strict=True)) if a != b), None)


@pytest.mark.parametrize("all_way_stop", [False, True])
def test_hosted_eagents_and_the_monitor_give_exactly_what_the_code_before_recorded(all_way_stop):
    key = str(all_way_stop).lower()
    want, want_labels = recorded()["digests"][key], recorded()["labels"][key]
    assert len(want) == len(want_labels) == STEPS
    got, got_labels = play(all_way_stop, per_car=False)
    assert first_difference(got, want) is None, f"first differing commands: step {first_difference(got, want)}"
    assert first_difference(got_labels, want_labels) is None, \
        f"first differing labels: state {first_difference(got_labels, want_labels)}"
    reference, _ = play(all_way_stop, per_car=True)
    assert first_difference(reference, want) is None, f"per car: first differing step {first_difference(reference, want)}"


def jam_conf(all_way_stop: bool) -> TrialsConfig:
    """Ten e-agents of every strategy on a 3x3 grid, some breaking the rules, all in each other's way."""
    return TrialsConfig.from_dict({
        "version": 0, "problem_domain": "dubins_traffic",
        "rnd": {"version": 0, "length": 3, "transform": [0, 0, 0], "shape": [3, 3]},
        "e-agents": [{"type": f"fmrc/{STRATEGIES[i % 3]}", "name": f"a{i}",
                      "params": {"rule_breaking": 0.3} if i % 4 == 1 else {}} for i in range(10)],
        "duration_bounds": [1000, 1000], "number_trials": 1, "all_way_stop": all_way_stop})


@pytest.mark.skipif(policy_kernels.kernel() is None, reason="numba is not importable here: no compiled policies")
@pytest.mark.parametrize("all_way_stop", [False, True])
@pytest.mark.parametrize("conf", [dense_conf, jam_conf])
def test_the_compiled_policies_give_numpys_commands_bit_for_bit_through_jams(conf, all_way_stop):
    """`policy_kernels` against numpy's path of `act_all` on the same states, every command to the
    bit, for 1500 states with the ego standing still in its lane: queues form behind it and at the
    squares, so cars squeeze past, wait at and enter squares, break the rules and come back."""
    core = MaestroCore(conf(all_way_stop), seed=5, clock="lockstep")
    problemjson = next(e.msg.problemjson for e in core.begin(0) if isinstance(e, Publish) and e.name == INSTANCE)
    compiled, numpy_path = EAgentHost(problemjson), EAgentHost(problemjson, compiled=False)
    _, events = core.handle_mode(Mode.START, 1)
    standing = 0
    for k in range(1500):
        state: ModelStates = next(e.msg for e in events if isinstance(e, Publish) and e.name == MODEL_STATES)
        names, commands = compiled.commands(state)
        want = numpy_path.commands(state)
        assert command_bytes(names, commands) == command_bytes(*want), f"state {k}: {commands} != {want[1]}"
        standing += sum(c.linear.x == 0.0 for c in commands)
        for car, cmd in zip(names, commands, strict=True):
            core.handle_velocity(car, cmd, 0)
        core.handle_velocity("ego", twist(0.0, 0.0), 0)
        events = core.step(wall_ns=0)
    print(f"{standing} of {1500 * len(compiled.agents)} commands were to stand")
    assert standing > 500, f"only {standing} commands to stand: no jam to test the waits with"


@pytest.mark.skipif(not loops.warm_up("standing_update"), reason="numba is not importable here: no compiled loop")
def test_the_compiled_standing_tracker_matches_numpys_bit_for_bit():
    """`StandingTracker.update` compiled against numpy's path: cars creeping by about the 2 cm
    threshold, standing, leaving and joining, every answer and every kept time and position equal."""
    from fmrc.domains.dubins_traffic.paths import StandingTracker

    rng = np.random.default_rng(3)
    compiled, numpy_path = StandingTracker(), StandingTracker(compiled=False)
    names = [f"c{i}" for i in range(8)]
    xy = rng.uniform(-5, 5, (8, 2))
    stood = 0
    for k in range(3000):
        if k % 500 == 499:  # a car leaves, another joins (the carry-over path)
            names = names[1:] + [f"n{k}"]
            xy = np.vstack([xy[1:], rng.uniform(-5, 5, (1, 2))])
        step = rng.choice([0.0, 0.0199, 0.02, 0.0201, 0.3], size=(8, 1), p=[0.96, 0.01, 0.01, 0.01, 0.01]) \
            * rng.choice([-1.0, 1.0], size=(8, 2))
        xy = xy + step / np.sqrt(2)
        poses = np.column_stack([xy, np.zeros(8)])  # the trackers get a (N, 3) array's first columns
        got = compiled.update(k * 0.05, names, poses[:, :2])
        want = numpy_path.update(k * 0.05, names, poses[:, :2])
        assert got.tolist() == want.tolist(), k
        assert compiled._since.tobytes() == numpy_path._since.tobytes()
        assert compiled._xy.tobytes() == numpy_path._xy.tobytes()
        stood += int(got.sum())
    assert stood > 1000  # cars did stand long, and start again


WITHOUT_NUMBA = """
import logging, sys
sys.modules["numba"] = None  # as on a machine where numba cannot be installed: its import fails
logging.basicConfig(level=logging.WARNING)
sys.path.insert(0, {tests!r})
from dubins_traffic.test_eagents_commands import play
print(",".join(play(False, per_car=False)[0][:60]))
"""


def test_without_numba_the_e_agents_play_numpys_path_with_the_same_commands_and_say_so():
    """No numba (a platform without its wheels): the node's log says the policies run without their
    compiled part, and the commands are the recorded ones all the same."""
    import subprocess

    got = subprocess.run([sys.executable, "-c", WITHOUT_NUMBA.format(tests=str(Path(__file__).resolve().parents[1]))],
                         capture_output=True, text=True, timeout=120, check=True)
    assert got.stdout.strip().split(",") == recorded()["digests"]["false"][:60]
    assert "the e-agents' policies run without their compiled part (ModuleNotFoundError" in got.stderr


if __name__ == "__main__":
    played = {str(s).lower(): play(s, per_car=False) for s in (False, True)}
    RECORDING.write_text(json.dumps({
        "what": "per step, sha256[:16] of the e-agents' names and commands, and of the monitor's labels and "
                "infractions of each state (tests/dubins_traffic/test_eagents_commands.py)",
        "steps": STEPS, "digests": {k: v[0] for k, v in played.items()},
        "labels": {k: v[1] for k, v in played.items()}}, indent=0) + "\n")
    sys.exit(0)
