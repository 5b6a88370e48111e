"""A Dubins-traffic controller that misbehaves on purpose, run as its own process by test_faults.py.

It answers every `ego/odom` with the command (--u, --omega) and plays trials
(READY, START) until the maestro stops answering; on top of that:

- ``--poll``: asks READY every 5 ms for the whole session, also during play;
- ``--skip N``: leaves every N-th state unanswered;
- ``--stale U``: between trials (from the end of a trial until its START was
  sent) it floods the command (U, 0): none of them may ever be applied;
- ``--organiser-attempts``: asks RESTART and RESET on the controller's key
  every 5 states of a trial (all must be refused);
- ``--intrude CARS``: never plays; drives the given cars with (--u, --omega)
  at 200 Hz and sends ``--malformed`` undecodable commands on ego's key.

It ends once the maestro has stopped answering for --give-up-after seconds
(or on Ctrl-C) and writes to --stats what it sent and how the maestro replied.
"""

from __future__ import annotations

import argparse
import json
import sys
import threading
import time

from fmrc.bus import Bus, BusConfig, BusError, Publisher
from fmrc.domains.dubins_traffic.messages import Odometry, twist
from fmrc.domains.dubins_traffic.protocol import INSTANCE, MODE, odom_key, velocity_key
from fmrc.domains.dubins_traffic.runner import Mode
from fmrc.msgs import ModeReply, ModeRequest, ProblemInstanceJSON


def main() -> int:
    p = argparse.ArgumentParser()
    p.add_argument("--connect", required=True)
    p.add_argument("--name", default="misbehaving_controller")
    p.add_argument("--u", type=float, default=0.05)
    p.add_argument("--omega", type=float, default=0.0)
    p.add_argument("--poll", action="store_true")
    p.add_argument("--skip", type=int, default=0)
    p.add_argument("--stale", type=float)
    p.add_argument("--organiser-attempts", action="store_true")
    p.add_argument("--intrude", nargs="*", default=None)
    p.add_argument("--malformed", type=int, default=0)
    p.add_argument("--forge-sender", metavar="PREFIX",
                   help="--intrude: attach the identity of the live node whose id starts with PREFIX")
    p.add_argument("--give-up-after", type=float, default=2.0)
    p.add_argument("--stats", required=True, help="JSON file written at the end")
    args = p.parse_args()
    bus = Bus(BusConfig(connect=[args.connect]), args.name)
    stats = {"sender": bus.sender_id, "answers": 0, "skipped": 0, "stale_sent": 0, "starts": 0,
             "organiser_requests": 0, "organiser_accepted": 0, "intruded": 0}
    try:
        if args.intrude is not None:
            intrude(bus, args, stats)
        else:
            play(bus, args, stats)
    except KeyboardInterrupt:
        pass
    finally:
        with open(args.stats, "w") as f:
            json.dump(stats, f)
        bus.close()
    return 0


def mode(bus: Bus, m: Mode) -> bool:
    return bus.call(MODE, ModeRequest(int(m)), ModeReply, timeout=2.0).result


def play(bus: Bus, args, stats: dict) -> None:
    pub = bus.publisher(velocity_key("ego"))
    lock = threading.Lock()
    between = threading.Event()  # no trial in progress (for us): the time to send stale commands
    between.set()
    states = {"n": 0}

    def on_instance(msg: ProblemInstanceJSON) -> None:
        if not msg.problemjson:
            between.set()

    def on_odom(msg: Odometry) -> None:
        if between.is_set():
            return
        with lock:
            states["n"] += 1
            n = states["n"]
        if args.skip and n % args.skip == 0:
            stats["skipped"] += 1
            return
        pub.put(twist(args.u, args.omega))
        stats["answers"] += 1

    bus.subscribe(INSTANCE, ProblemInstanceJSON, on_instance)
    bus.subscribe(odom_key("ego"), Odometry, on_odom)
    silent_since = time.monotonic()
    attempted_at = 0
    while True:
        if args.organiser_attempts and not between.is_set() and states["n"] >= attempted_at + 5:
            attempted_at = states["n"]
            for m in (Mode.RESTART, Mode.RESET):
                stats["organiser_requests"] += 1
                try:
                    stats["organiser_accepted"] += bool(mode(bus, m))
                except BusError:
                    pass
        if args.stale is not None and between.is_set():
            pub.put(twist(args.stale, 0.0))
            stats["stale_sent"] += 1
        try:
            ready = mode(bus, Mode.READY)
            silent_since = time.monotonic()
        except BusError:
            if time.monotonic() - silent_since > args.give_up_after:
                return
            time.sleep(0.05)
            continue
        if ready and between.is_set():  # READY: a trial is on offer
            if args.stale is not None:
                pub.put(twist(args.stale, 0.0))  # immediately before START: it arrives before it,
                stats["stale_sent"] += 1         # and the maestro stamps commands as they arrive
            between.clear()
            with lock:
                states["n"] = 0
            attempted_at = 0
            try:
                if mode(bus, Mode.START):
                    stats["starts"] += 1
                else:
                    between.set()
            except BusError:
                between.set()
        time.sleep(0.005 if args.poll else 0.05)


def intrude(bus: Bus, args, stats: dict) -> None:
    if args.forge_sender:  # an attachment is only a claim: take another node's, as seen in its liveliness token
        forged = next(n for n in bus.alive_nodes(2.0) if n.startswith(args.forge_sender))
        stats["forged"] = forged
        pubs = {car: Publisher(bus, bus.key(velocity_key(car)), False, sender=forged) for car in args.intrude}
    else:
        pubs = {car: bus.publisher(velocity_key(car)) for car in args.intrude}
    ego = bus.publisher(velocity_key("ego"))
    time.sleep(0.5)  # let the bus learn of the maestro's subscriptions: no put may be dropped
    for _ in range(args.malformed):
        ego.put_bytes(b'{"linear": "fast"}')
    silent_since = time.monotonic()
    while time.monotonic() - silent_since < args.give_up_after:
        for pub in pubs.values():
            pub.put(twist(args.u, args.omega))
            stats["intruded"] += 1
        try:
            mode(bus, Mode.READY)
            silent_since = time.monotonic()
        except BusError:
            pass
        time.sleep(0.005)


if __name__ == "__main__":
    sys.exit(main())
