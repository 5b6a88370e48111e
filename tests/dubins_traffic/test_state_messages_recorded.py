"""Every message the maestro publishes in play (each state, every car's odometry, in order) and every
measurement of the pose tracker (noiseless, and noisy with latency and dropout) are exactly those
recorded: a seeded trial with ten wander e-agents on a rotated 4x4 grid, the ego circling, played
in-process as the maestro plays it.  Recorded with the code before the maestro's, the tracker's and the
messages' per-step work was cut (``tests/samples/dubins_traffic-state-messages.json``); re-record only for
a deliberate change of behaviour: ``python -m tests.dubins_traffic.test_state_messages_recorded``."""

from __future__ import annotations

import hashlib
import json
import sys
from pathlib import Path

from fmrc.bus import codec
from fmrc.domains.dubins_traffic.eagents_node import EAgentHost
from fmrc.domains.dubins_traffic.instance import TrialsConfig
from fmrc.domains.dubins_traffic.messages import twist
from fmrc.domains.dubins_traffic.protocol import INSTANCE, MODEL_STATES
from fmrc.domains.dubins_traffic.runner import IN_PROCESS, MaestroCore, Mode, Publish
from fmrc.domains.dubins_traffic.tracker import TrackerConfig, TrackerCore

RECORDING = Path(__file__).resolve().parents[1] / "samples" / "dubins_traffic-state-messages.json"
STEPS = 300
CHUNK = 50  # steps per digest
AGENTS = 10
TRACKERS = {"exact": TrackerConfig(), "noisy": TrackerConfig(rate=7.0, noise_xy=0.05, noise_theta=0.02,
                                                              latency=0.12, dropout=0.2)}


def play(steps: int = STEPS) -> dict[str, list[str]]:
    """Per `CHUNK` steps, sha256[:16] of the keys and encoded messages the maestro published, and of each
    tracker's encoded measurements."""
    conf = TrialsConfig.from_dict({
        "version": 0, "problem_domain": "dubins_traffic",
        "rnd": {"version": 0, "length": 3, "transform": [1, 2, -0.3], "shape": [4, 4]},
        "e-agents": [{"type": "fmrc/wander", "name": f"a{i}"} for i in range(AGENTS)],
        "duration_bounds": [1000, 1000], "number_trials": 1})
    core = MaestroCore(conf, seed=3, clock="lockstep", owners={f"a{i}": IN_PROCESS for i in range(AGENTS)})
    problemjson = next(e.msg.problemjson for e in core.begin(0) if isinstance(e, Publish) and e.name == INSTANCE)
    host = EAgentHost(problemjson)
    trackers = {name: TrackerCore.for_trial(problemjson, c) for name, c in TRACKERS.items()}
    _, events = core.handle_mode(Mode.START, 1, sender="controller")
    hashes = {name: hashlib.sha256() for name in ("maestro", *trackers)}
    digests: dict[str, list[str]] = {name: [] for name in hashes}
    for k in range(steps):
        for e in events:
            if isinstance(e, Publish):
                hashes["maestro"].update(e.name.encode() + b"\0" + codec.encode(e.msg) + b"\0")
        state = next(e.msg for e in events if isinstance(e, Publish) and e.name == MODEL_STATES)
        for name, tracker in trackers.items():
            for m in tracker.observe_states(state):
                hashes[name].update(codec.encode(m) + b"\0")
        if k % CHUNK == CHUNK - 1:
            for name, h in hashes.items():
                digests[name].append(h.hexdigest()[:16])
                hashes[name] = hashlib.sha256()
        core.handle_velocities(*host.commands(state), 5, "maestro", 5, in_process=True)
        core.handle_velocity("ego", twist(0.3, 0.25 if k < 150 else -0.6), 5, "controller", 5)
        events = core.step(wall_ns=0)
    return digests


def test_the_maestro_and_the_tracker_publish_exactly_what_the_code_before_recorded():
    want = json.loads(RECORDING.read_text())["digests"]
    got = play()
    for name, digests in want.items():
        assert len(digests) == STEPS // CHUNK
        diff = next((k for k, (a, b) in enumerate(zip(got[name], digests, strict=True)) if a != b), None)
        assert diff is None, f"{name}: first differing messages in steps {diff * CHUNK}-{diff * CHUNK + CHUNK - 1}"


if __name__ == "__main__":
    RECORDING.write_text(json.dumps({
        "what": f"per {CHUNK} steps, sha256[:16] of the maestro's published keys and messages and of each pose "
                "tracker's measurements (tests/dubins_traffic/test_state_messages_recorded.py)",
        "steps": STEPS, "digests": play()}, indent=0) + "\n")
    sys.exit(0)
