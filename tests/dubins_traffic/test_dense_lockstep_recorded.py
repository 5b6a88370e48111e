"""Dense traffic played in-process as the maestro plays it (``--eagents maestro``) gives exactly what the
code before the e-agents' bounds and the maestro's batched commands gave: twenty e-agents of every
strategy on a rotated 5x5 grid, some breaking the rules, with and without all-way stops; every
e-agent's command through ``EAgentHost`` and ``MaestroCore.handle_velocities`` (a few bad commands
mixed into the batch: an unknown car, NaN, out of bounds with extra components), every state, the
maestro's trajectory rows, violations and rejections.  Recorded with the code of commit 608d273
(``tests/samples/dubins_traffic-dense-lockstep.json``; its ``handle_velocity`` per car in place of
``handle_velocities``); re-record only for a deliberate change of behaviour:
``python -m tests.dubins_traffic.test_dense_lockstep_recorded``.  The per-car path (``EAgent.act``)
is compared too, over the first `PER_CAR_STEPS` steps."""

from __future__ import annotations

import hashlib
import json
import sys
from pathlib import Path

import msgspec
import pytest

from fmrc.domains.dubins_traffic.eagents import EAgent, agent_seed
from fmrc.domains.dubins_traffic.eagents_node import EAgentHost
from fmrc.domains.dubins_traffic.instance import TrialsConfig
from fmrc.domains.dubins_traffic.messages import ModelStates, Twist, Vector3, twist
from fmrc.domains.dubins_traffic.protocol import INSTANCE, MODEL_STATES
from fmrc.domains.dubins_traffic.runner import IN_PROCESS, MaestroCore, Mode, Publish

from .test_eagents_commands import command_bytes, first_difference, state_commands

RECORDING = Path(__file__).resolve().parents[1] / "samples" / "dubins_traffic-dense-lockstep.json"
STEPS = 400
PER_CAR_STEPS = 100  # the per-car path, slower, on the first steps only
CHUNK = 20  # steps per digest
AGENTS = 20
STRATEGIES = ("wander", "blocker", "follower")
BAD = (("nobody", twist(0.1, 0.1)), (None, twist(float("nan"), 0.0)),
       (None, Twist(Vector3(9.0, 0.5, 0.0), Vector3(0.0, 0.0, 7.0))))


def dense_conf(all_way_stop: bool) -> TrialsConfig:
    return TrialsConfig.from_dict({
        "version": 0, "problem_domain": "dubins_traffic",
        "rnd": {"version": 0, "length": 3, "transform": [1, 2, -0.3], "shape": [5, 5]},
        "e-agents": [{"type": f"fmrc/{STRATEGIES[i % 3]}", "name": f"a{i}",
                      "params": {"rule_breaking": 0.5} if i % 4 == 1 else {}} for i in range(AGENTS)],
        "duration_bounds": [1000, 1000], "number_trials": 1, "all_way_stop": all_way_stop})


def play(all_way_stop: bool, per_car: bool, steps: int = STEPS, planar: bool = False) -> list[str]:
    """Per `CHUNK` steps, the digest of every e-agent's command (exact bits); last (after all `STEPS`),
    the digest of the maestro's rows, violations and rejections.  The ego circles slowly; every 50 steps the batch also
    holds the `BAD` commands (None: an e-agent's car).  `planar`: as the maestro's node plays them, the
    e-agents' commands as (u, omega) pairs (`EAgentHost.planar`, `MaestroCore.handle_planar`), the bad
    ones after them in a call of their own."""
    owners = {f"a{i}": IN_PROCESS for i in range(AGENTS)}
    core = MaestroCore(dense_conf(all_way_stop), seed=7, clock="lockstep", owners=owners)
    problemjson = next(e.msg.problemjson for e in core.begin(0) if isinstance(e, Publish) and e.name == INSTANCE)
    host = EAgentHost(problemjson)
    inst = core.trial.instance
    agents = [EAgent(a.name, inst, a.strategy, a.params, agent_seed(a.name, problemjson)) for a in inst.e_agents]
    _, events = core.handle_mode(Mode.START, 1, sender="controller")
    digests, h = [], hashlib.sha256()
    for k in range(steps):
        state: ModelStates = next(e.msg for e in events if isinstance(e, Publish) and e.name == MODEL_STATES)
        if planar:
            names, pairs = host.planar(state)
            commands = [twist(*c) for c in pairs]
        else:
            names, commands = state_commands(state, agents if per_car else None, host)
        h.update(command_bytes(names, commands))
        if k % CHUNK == CHUNK - 1:
            digests.append(h.hexdigest()[:16])
            h = hashlib.sha256()
        bad_names = [car or names[i % len(names)] for i, (car, _) in enumerate(BAD)] if k % 50 == 7 else []
        bad = [cmd for _, cmd in BAD] if bad_names else []
        if planar:
            core.handle_planar(names, pairs, 5, "maestro", 5, in_process=True)
            core.handle_velocities(bad_names, bad, 5, "maestro", 5, in_process=True)
        else:
            core.handle_velocities([*names, *bad_names], [*commands, *bad], 5, "maestro", 5, in_process=True)
        core.handle_velocity("ego", twist(0.2, 0.3), 5, "controller", 5)
        events = core.step(wall_ns=0)
    if steps < STEPS:
        return digests
    t = core.trial
    record = [list(t.rows), t.violations, t.rejected, t.violation_counts, t.rejected_counts]
    digests.append(hashlib.sha256(msgspec.json.encode(record)).hexdigest()[:16])
    return digests


@pytest.mark.parametrize("all_way_stop", [False, True])
def test_dense_traffic_gives_exactly_what_the_code_before_recorded(all_way_stop):
    want = json.loads(RECORDING.read_text())["digests"][str(all_way_stop).lower()]
    assert len(want) == STEPS // CHUNK + 1
    got = play(all_way_stop, per_car=False)
    diff = first_difference(got, want)
    assert diff is None, ("the maestro's record differs" if diff == len(want) - 1
                          else f"first differing commands: steps {diff * CHUNK}-{diff * CHUNK + CHUNK - 1}")
    reference = play(all_way_stop, per_car=True, steps=PER_CAR_STEPS)
    assert first_difference(reference, want[:len(reference)]) is None, \
        f"per car: first differing chunk {first_difference(reference, want[:len(reference)])}"
    assert play(all_way_stop, per_car=False, planar=True) == want, "as pairs (the maestro's node's way): differs"


if __name__ == "__main__":
    RECORDING.write_text(json.dumps({
        "what": f"per {CHUNK} steps, sha256[:16] of the e-agents' names and commands; last, of the maestro's rows, "
                "violations and rejections (tests/dubins_traffic/test_dense_lockstep_recorded.py)",
        "steps": STEPS, "digests": {str(s).lower(): play(s, per_car=False) for s in (False, True)}}, indent=0) + "\n")
    sys.exit(0)
