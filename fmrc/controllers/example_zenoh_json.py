"""An integrator-chains controller that needs nothing but `zenoh` and `json`.

It is the proof that any language with a Zenoh binding can compete: everything
it does is spelled out in docs/protocol.md, and a port to C, Rust or Java is a
line-for-line translation.  It always attempts the instance (it says so: it
has no way to decide realizability) and drives the output to each goal's box
centre in turn with a per-axis linear law, clipped to U's box.

    python fmrc/controllers/example_zenoh_json.py --connect tcp/127.0.0.1:7447
"""

import argparse
import json
import math
import os
import socket
import sys
import threading
import time

import zenoh

RESET, RESTART, PAUSE, UNPAUSE, READY, START = range(6)


def box(poly, n):
    """(lower, upper) per axis of an axis-aligned H-polytope {y: H y <= K}."""
    lo, hi = [-math.inf] * n, [math.inf] * n
    for row, k in zip(poly["H"], poly["K"]):
        for j, h in enumerate(row):
            if h > 0:
                hi[j] = min(hi[j], k / h)
            elif h < 0:
                lo[j] = max(lo[j], k / h)
    return lo, hi


class Controller:
    def __init__(self, session, ns):
        self.session, self.ns = session, ns
        # who we are on the bus: the runner binds the trial to the sender of START, accepts inputs
        # from that sender only, and ends the trial (controller_lost) when our liveliness token goes
        self.identity = self.key(f"example_zenoh_json/{os.getpid()}@{socket.gethostname()}")
        self.token = session.liveliness().declare_token(f"fmrc/nodes/{self.identity}")
        self.pub = session.declare_publisher(self.key("input"), encoding=zenoh.Encoding.APPLICATION_JSON,
                                             congestion_control=zenoh.CongestionControl.BLOCK)
        self.instance = None
        self.got_instance = threading.Event()
        self.trial_over = threading.Event()
        self.active = False
        self.lock = threading.Lock()
        session.declare_subscriber(self.key("dynamaestro/probleminstance_JSON"), self.on_instance)
        session.declare_subscriber(self.key("state"), self.on_state)

    def key(self, name):
        return f"{self.ns}/{name}" if self.ns else name

    def mode(self, mode):
        for reply in self.session.get(self.key("dynamaestro/mode"), payload=json.dumps({"mode": mode}), timeout=2.0,
                                      attachment=self.identity):
            if reply.ok is not None:
                return json.loads(reply.ok.payload.to_bytes())["result"]
        return None  # nobody answered

    def on_instance(self, sample):
        self.instance = json.loads(sample.payload.to_bytes())
        self.got_instance.set()

    def on_state(self, sample):
        msg = json.loads(sample.payload.to_bytes())
        with self.lock:
            if not msg["v"]["point"]:
                self.active = False
                self.trial_over.set()
            elif self.active and msg["header"]["stamp"] != self.instance["stamp"]:
                # (the initial state has the instance's stamp: the decision answered it already,
                # and it may arrive after the instance; a second answer would be rejected as late)
                self.send(msg["header"]["stamp"], self.act(msg["v"]["point"]))

    def send(self, stamp, point):
        self.pub.put(json.dumps({"header": {"stamp": stamp, "frame_id": "map"}, "v": {"point": point}}),
                     attachment=self.identity)

    def prepare(self, problem):
        self.n = len(problem["Y"]["H"][0])
        self.m = len(problem["Xinit"]) // self.n
        self.goals = [box(g, self.n) for g in problem["goals"]]
        self.umax = box(problem["U"], self.n) if problem.get("U") else ([-1.0] * self.n, [1.0] * self.n)
        self.goal = 0
        self.a = 0.3 if self.m > 1 else 1.0  # slow poles keep the linear law inside U on the default boxes

    def act(self, x):
        n, m = self.n, self.m
        lo, hi = self.goals[self.goal]
        if all(lo[j] <= x[j] <= hi[j] for j in range(n)):
            self.goal = (self.goal + 1) % len(self.goals)
            lo, hi = self.goals[self.goal]
        u = []
        for j in range(n):
            target = (lo[j] + hi[j]) / 2
            v = -math.comb(m, 0) * self.a ** m * (x[j] - target)
            for i in range(1, m):
                v -= math.comb(m, i) * self.a ** (m - i) * x[i * n + j]
            u.append(min(max(v, self.umax[0][j]), self.umax[1][j]))
        return u

    def play(self, trials, wait_s=60.0):
        played = 0
        last_answer, heard = time.monotonic(), False
        while trials is None or played < trials:
            ready = self.mode(READY)
            if ready is None:  # no runner yet (allow wait_s to start) or any more (give up after 5 s)
                if time.monotonic() - last_answer > (5.0 if heard else wait_s):
                    return played
                time.sleep(0.05)
                continue
            last_answer, heard = time.monotonic(), True
            if not ready:
                time.sleep(0.05)
                continue
            self.got_instance.clear()
            self.trial_over.clear()
            if not self.mode(START) or not self.got_instance.wait(5.0):
                continue
            problem = json.loads(self.instance["problemjson"])
            self.prepare(problem)
            with self.lock:  # the first input is the decision: non-empty means "realizable"
                self.active = True
                self.send(self.instance["stamp"], self.act(problem["Xinit"]))
            if not self.wait_trial_over():
                return played
            played += 1
        return played

    def wait_trial_over(self):
        """Until the trial's end (an empty state): False when the runner is gone (no answer for
        5 s); True, too, when the end was lost (the runner has offered the next trial for 1 s)."""
        silent_since, ready_since = time.monotonic(), None
        while not self.trial_over.wait(0.5):
            ready = self.mode(READY)  # during a trial: false, and nothing is recorded
            now = time.monotonic()
            if ready is None:
                if now - silent_since > 5.0:
                    return False
                continue
            silent_since = now
            if not ready:
                ready_since = None
            elif ready_since is None:
                ready_since = now
            elif now - ready_since >= 1.0:
                return True
        return True


def zenoh_config(args):
    """The Zenoh configuration of every documented way to connect (docs/protocol.md, "Connecting")."""
    if args.zenoh_config:  # e.g. a team's file from `fmrc secure init`: complete as it is
        return zenoh.Config.from_file(args.zenoh_config)
    conf = zenoh.Config()
    # a client talks through the router; a peer gets direct links to the other peers it learns
    # of by gossip (with --no-gossip it learns of none and talks through the router)
    mode = args.mode or ("peer" if args.listen else "client")
    conf.insert_json5("mode", json.dumps(mode))
    conf.insert_json5("listen/endpoints", json.dumps(args.listen))
    conf.insert_json5("connect/endpoints", json.dumps(args.connect or ["tcp/127.0.0.1:7447"]))
    conf.insert_json5("scouting/multicast/enabled", "false")
    if args.no_gossip:
        conf.insert_json5("scouting/gossip/enabled", "false")
    # announce a 1 s lease, as fmrc's nodes do: the runner then notices within about a second
    # that this controller froze or lost its link (Zenoh's default lease is 10 s)
    conf.insert_json5("transport/link/tx/lease", "1000")
    conf.insert_json5("transport/link/tx/keep_alive", "4")
    return conf


def main():
    p = argparse.ArgumentParser()
    p.add_argument("--connect", action="append", default=[])
    p.add_argument("--listen", action="append", default=[], help="listen too (as a peer), e.g. tcp/127.0.0.1:0")
    p.add_argument("--mode", choices=["client", "peer"], help="Zenoh mode (default: peer with --listen, else client)")
    p.add_argument("--no-gossip", action="store_true", help="a peer that does not take part in gossip scouting")
    p.add_argument("--namespace", default="")
    p.add_argument("--zenoh-config", help="a complete Zenoh configuration file (then the options above are ignored)")
    p.add_argument("--trials", type=int)
    p.add_argument("--wait", type=float, default=60.0, help="seconds to wait for a runner to answer (default 60)")
    args, _ = p.parse_known_args()
    conf = zenoh_config(args)
    session = zenoh.open(conf)
    try:
        played = Controller(session, args.namespace).play(args.trials, args.wait)
        print(f"played {played} trials", file=sys.stderr)
        if played == 0:
            print(f"no runner answered on {args.connect or ['tcp/127.0.0.1:7447']}" + (
                  ": this peer does not gossip, and a Zenoh router does not forward between peers, so it"
                  " hears only the peers it connects to itself; connect as a client (--mode client) or"
                  " as a peer with gossip" if args.no_gossip and conf.get_json("mode") == '"peer"' else ""),
                  file=sys.stderr)
    except KeyboardInterrupt:
        pass
    finally:
        session.close()


if __name__ == "__main__":
    main()
