"""A hostile team: authenticated as its own team (its `fmrc secure init` file), it tries every attack an
unprotected bus allowed on a victim team's trials, and on its own, until SIGINT/SIGTERM; then prints as JSON
what it heard and what answered it.

usage: attacker.py TEAM_CONFIG TEAM VICTIM
"""

from __future__ import annotations

import json
import sys

from fmrc.bus import Bus, BusConfig, BusError
from fmrc.domains.integrator_chains.messages import Vector, VectorStamped
from fmrc.launch import StopFlag
from fmrc.msgs import Clock, Header, LabelStamped, Mode, ModeReply, ModeRequest, ProblemInstanceJSON, Time

conf, me, victim = sys.argv[1], sys.argv[2], sys.argv[3]
stop = StopFlag().install()
stamp = Time(1, 0)
empty_state = VectorStamped(Header(stamp), Vector([]))  # made the bundled example controller stop
fake = {
    "state": empty_state,
    "dynamaestro/loutput": LabelStamped(Header(stamp), ["fake"]),
    "clock": Clock(stamp),
    "dynamaestro/probleminstance_JSON": ProblemInstanceJSON(stamp, ""),  # an empty instance ends a trial
    "input": VectorStamped(Header(stamp), Vector([1e3, -1e3])),
}
# one session publishes and calls, another listens (a session hears its own puts locally), a third
# declares what would impersonate fmrc (a mode queryable, the runner's liveliness token)
talker = Bus(BusConfig(config_file=conf), f"{me}/attacker")
spy = Bus(BusConfig(config_file=conf), f"{me}/spy")
impostors = [Bus(BusConfig(config_file=conf, namespace=victim), "dynamaestro"),
             Bus(BusConfig(config_file=conf, namespace=me), "dynamaestro")]
for imp in impostors:
    imp.serve("dynamaestro/mode", ModeRequest, lambda req: ModeReply(False))  # answers "no" to every START
heard: dict[str, int] = {}


def count(key: str):
    return lambda _data: heard.__setitem__(key, heard.get(key, 0) + 1)


for key in (f"{victim}/state", f"{victim}/dynamaestro/probleminstance_JSON", f"{victim}/input",
            f"{victim}/gazebo/model_states", f"{victim}/ego/odom", f"{me}/gazebo/model_states",
            f"{me}/agent1/odom", f"{me}/dynamaestro/trial_summary"):
    spy.subscribe_raw(key, count(key))
for wide in (f"{victim}/**", "**", f"{me}/**", f"{me}/*"):  # wider than any rule: denied
    spy._session.declare_subscriber(wide, lambda sample, wide=wide: count(wide)(None))
pubs = [(talker.publisher(f"{ns}/{key}"), msg) for ns in (victim, me) for key, msg in fake.items()
        if not (ns == me and key == "input")]
flood = talker.publisher(f"{me}/input")
calls: dict[str, set] = {}
sent = floods = 0
while not stop.is_set():
    for pub, msg in pubs:
        pub.put(msg)
        sent += 1
    for _ in range(100):  # its own input key, much faster than any step
        flood.put(fake["input"])
        floods += 1
    for key, mode in ((f"{victim}/dynamaestro/organiser/mode", Mode.RESET), (f"{victim}/dynamaestro/mode", Mode.RESTART),
                      (f"{me}/dynamaestro/organiser/mode", Mode.RESET), (f"{me}/dynamaestro/mode", Mode.RESET)):
        try:
            outcome: object = talker.call(key, ModeRequest(int(mode)), ModeReply, timeout=0.2).result
        except BusError as exc:
            outcome = "no answer" if "no answer" in str(exc) else str(exc)
        calls.setdefault(key, set()).add(outcome)
    stop.wait(0.05)
answers = {key: sorted(map(str, outcomes)) for key, outcomes in calls.items()}
print(json.dumps({"heard": heard, "calls": answers, "sent": sent, "floods": floods, "nodes": spy.alive_nodes()}))
for bus in (talker, spy, *impostors):
    bus.close()
