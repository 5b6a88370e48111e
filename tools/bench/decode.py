"""What a received message costs to decode with fmrc's checks, against msgspec's bare typed decode.

Every payload a node receives goes through `fmrc.bus.codec.decode`: the size limit, the nesting
limit, the duplicate-key check (msgspec keeps a repeated key's last value silently), then msgspec's
typed decode and the message's own validation.  The duplicate-key check of a text whose key names
repeat (every pose's ``x``) needs an untyped decode written out again; its verdict is kept by the
text's skeleton, so a message of the same shape (the next state of the same cars) costs one
lookup.  Per message: the bare typed decode (msgspec's, the baseline), fmrc's decode of a shape seen
before (every message after a node's first), and of a shape never seen (the full check, as
every message before the skeletons were kept); the ratios are to the baseline.

    .venv/bin/python tools/bench/decode.py [--count 2000]
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import msgspec

sys.path.insert(0, str(Path(__file__).resolve().parents[2]))

from fmrc.bus import codec  # noqa: E402
from fmrc.domains.dubins_traffic.instance import TrialsConfig  # noqa: E402
from fmrc.domains.dubins_traffic.messages import ModelStates, Odometry, TrackedPoses, twist  # noqa: E402
from fmrc.domains.dubins_traffic.protocol import EGO_ODOM, MODEL_STATES  # noqa: E402
from fmrc.domains.dubins_traffic.runner import MaestroCore, Mode, Publish  # noqa: E402
from fmrc.domains.dubins_traffic.tracker import TrackerConfig, TrackerCore  # noqa: E402
from fmrc.domains.integrator_chains.messages import Vector, VectorStamped  # noqa: E402
from fmrc.msgs import Header, Time  # noqa: E402


def dubins_messages(cars: int) -> list[tuple[str, bytes, type]]:
    """A state, the ego's odometry and a tracker measurement of a lockstep trial with `cars` - 1 e-agents,
    after 20 steps (full-precision poses)."""
    conf = TrialsConfig.from_dict({
        "version": 0, "problem_domain": "dubins_traffic",
        "rnd": {"version": 0, "length": 3, "transform": [1, 2, -0.3], "shape": [6, 6]},
        "e-agents": [{"type": "fmrc/wander", "name": f"a{i}"} for i in range(cars - 1)],
        "duration_bounds": [1000, 1000], "number_trials": 1})
    core = MaestroCore(conf, seed=1, clock="lockstep")
    problemjson = next(e.msg.problemjson for e in core.begin(0) if isinstance(e, Publish))
    tracker = TrackerCore.for_trial(problemjson, TrackerConfig())
    _, events = core.handle_mode(Mode.START, 1)
    for _ in range(20):
        for car in core.trial.cars:
            core.handle_velocity(car, twist(0.3, 0.1), 0)
        events = core.step(wall_ns=0)
    got = {e.name: e.msg for e in events if isinstance(e, Publish)}
    tracked = tracker.observe_states(got[MODEL_STATES])
    out = [(f"Dubins model_states, {cars} cars", codec.encode(got[MODEL_STATES]), ModelStates),
           (f"Dubins ego/odom ({cars} cars)", codec.encode(got[EGO_ODOM]), Odometry)]
    if tracked:
        out.append((f"Dubins tracker poses ({cars} cars)", codec.encode(tracked[-1]), TrackedPoses))
    return out


def per_call_us(fn, data: bytes, count: int) -> float:
    t0 = time.perf_counter()
    for _ in range(count):
        fn(data)
    return 1e6 * (time.perf_counter() - t0) / count


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--count", type=int, default=2000)
    args = ap.parse_args()
    messages = [*dubins_messages(11), *dubins_messages(51)]
    for nm in (3, 1000):
        msg = VectorStamped(Header(Time(1, 2), "map"), Vector([0.1 * k for k in range(nm)]))
        messages.append((f"integrator chains state, n*m = {nm}", codec.encode(msg), VectorStamped))
    print(f"# {' '.join(sys.argv)}  (us per decode, {args.count} each; ratios to msgspec's bare typed decode)")
    print(f"{'message':38} {'bytes':>6} {'bare us':>8} {'seen us':>8} {'ratio':>6} {'new us':>8} {'ratio':>6}")
    for name, data, type_ in messages:
        bare_decoder = msgspec.json.Decoder(type_)
        bare = per_call_us(bare_decoder.decode, data, args.count)
        codec.decode(data, type_)  # its skeleton kept, as after a node's first message of that shape
        seen = per_call_us(lambda d, t=type_: codec.decode(d, t), data, args.count)

        def unseen(d: bytes, t: type = type_) -> None:
            codec._passed.clear()  # every decode checks in full
            codec.decode(d, t)

        new = per_call_us(unseen, data, max(args.count // 4, 1))
        print(f"{name:38} {len(data):>6} {bare:>8.1f} {seen:>8.1f} {seen / bare:>6.2f} {new:>8.1f} {new / bare:>6.2f}")


if __name__ == "__main__":
    main()
