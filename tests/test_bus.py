"""The bus over real Zenoh sessions on loopback: names, codec, topics, services, liveliness."""

from __future__ import annotations

import json
import math
import subprocess
import sys
import threading
import time

import numpy as np
import pytest

from fmrc.bus import Bus, BusConfig, BusError, DecodeError, decode, encode, key_to_ros, ros_to_key
from fmrc.bus.names import NameError_
from fmrc.domains.integrator_chains.messages import Vector, VectorStamped
from fmrc.msgs import Header, ModeReply, ModeRequest, Time

from .conftest import REPO, wait_subscribed


def wait_until(pred, timeout=5.0):
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if pred():
            return True
        time.sleep(0.01)
    return pred()


# -- names and codec (no session needed) ---------------------------------------------
def test_ros_names_map_to_keys_with_namespace():
    assert ros_to_key("/dynamaestro/state") == "dynamaestro/state"
    assert ros_to_key("/dynamaestro/state", "team1") == "team1/dynamaestro/state"
    assert ros_to_key("state", "/a/b/") == "a/b/state"
    assert key_to_ros("team1/dynamaestro/state", "team1") == "/dynamaestro/state"
    for bad in ("/a//b", "/a/*", "/a/$x", "", "/", "a b"):
        with pytest.raises(NameError_):
            ros_to_key(bad)
    with pytest.raises(NameError_):
        key_to_ros("team2/state", "team1")


def test_codec_round_trip_and_numpy_values():
    msg = VectorStamped(Header(Time(1, 2)), Vector(list(np.array([1.5, -2.0]))))
    data = encode(msg)
    assert json.loads(data) == {"header": {"stamp": {"sec": 1, "nanosec": 2}, "frame_id": "map"},
                                "v": {"point": [1.5, -2.0]}}
    assert decode(data, VectorStamped) == msg


@pytest.mark.parametrize("payload, reason", [
    (b"not json", "malformed JSON"),
    (b'{"header": {"stamp": {"sec": 0, "nanosec": 0}}, "v": {"point": [NaN]}}', "malformed JSON"),
    (b'{"header": {"stamp": {"sec": 0, "nanosec": 0}}, "v": {"point": [null]}}', "invalid VectorStamped"),
    (b'{"header": {"stamp": {"sec": 0, "nanosec": 0}}, "v": {"point": "1,2"}}', "invalid VectorStamped"),
    (b'{"v": {"point": [1]}}', "invalid VectorStamped"),
])
def test_codec_rejects_bad_payloads_with_a_reason(payload, reason):
    with pytest.raises(DecodeError, match=reason):
        decode(payload, VectorStamped)


def test_encoded_nan_becomes_null_and_is_then_rejected():
    # msgspec writes NaN as null: a receiver must see it as invalid, never as a number
    data = encode(VectorStamped(Header(Time(0, 0)), Vector([math.nan])))
    with pytest.raises(DecodeError):
        decode(data, VectorStamped)


def test_default_config_is_loopback_client_without_multicast():
    conf = BusConfig().to_zenoh()
    text = str(conf)
    assert BusConfig().resolved_mode() == "client"
    assert BusConfig(listen=["tcp/127.0.0.1:1"]).resolved_mode() == "peer"
    assert "127.0.0.1:7447" in text
    with pytest.raises(BusError, match="PROTO/ADDRESS"):
        BusConfig(connect=["127.0.0.1:7447"]).to_zenoh()
    with pytest.raises(BusError, match="does not exist"):
        BusConfig(config_file="/nonexistent/zenoh.json5").to_zenoh()


def test_config_file_is_used(tmp_path, router):
    conf = tmp_path / "z.json5"
    conf.write_text('{ mode: "client", connect: { endpoints: ["%s"] }, scouting: { multicast: { enabled: false } } }'
                    % router)
    from fmrc.bus import Bus

    with Bus(BusConfig(config_file=str(conf)), "from_file") as bus:
        assert any(n.startswith("from_file/") for n in bus.alive_nodes())
    bad = tmp_path / "bad.json5"
    bad.write_text("{ mode: ")
    with pytest.raises(BusError, match="invalid"):
        BusConfig(config_file=str(bad)).to_zenoh()


# -- sessions ------------------------------------------------------------------
def test_publish_subscribe_typed_and_bad_messages_reported(bus_factory):
    a, b = bus_factory("a"), bus_factory("b")
    got, bad = [], []
    b.subscribe("/state", VectorStamped, got.append, on_error=bad.append)
    wait_subscribed(a, "/state")
    pub = a.publisher("/state")
    for i in range(50):
        pub.put(VectorStamped(Header(Time(i, 0)), Vector([float(i)])))
    raw = a.publisher("/state")
    raw.put_bytes(b"{garbage")
    assert wait_until(lambda: len(got) == 50 and len(bad) == 1)
    assert [m.header.stamp.sec for m in got] == list(range(50))  # reliable and in order
    assert "malformed JSON" in bad[0].reason and bad[0].payload == b"{garbage"


def test_inline_local_handles_the_sessions_own_puts_on_the_putting_thread_and_remote_ones_once(bus_factory):
    import threading

    runner, remote = bus_factory("runner"), bus_factory("controller")
    seen: list[tuple[int, str, str | None]] = []  # (stamp, handling thread, sender)
    runner.subscribe("/input", VectorStamped, lambda msg, sender: seen.append(
        (msg.header.stamp.sec, threading.current_thread().name, sender)), with_sender=True, inline_local=True)
    wait_subscribed(remote, "/input")
    hosted = runner.speaker("ros2_bridge/ros_node")  # what a bridge hosted on the runner's session speaks as
    local_pub, remote_pub = hosted.publisher("/input"), remote.publisher("/input")

    def put_locally() -> None:
        for i in range(20):
            local_pub.put(VectorStamped(Header(Time(i, 0)), Vector([0.0])))

    putter = threading.Thread(target=put_locally, name="bridge-executor")
    putter.start()
    putter.join()
    local = [s for s in seen if s[0] < 20]
    assert [s[0] for s in local] == list(range(20))  # each handled before its put returned, in order, once
    assert {s[1] for s in local} == {"bridge-executor"} and {s[2] for s in local} == {hosted.sender_id}
    for i in range(100, 110):
        remote_pub.put(VectorStamped(Header(Time(i, 0)), Vector([0.0])))
    assert wait_until(lambda: len(seen) == 30)
    time.sleep(0.2)
    far = seen[20:]
    assert len(seen) == 30 and [s[0] for s in far] == list(range(100, 110))  # none twice
    assert "bridge-executor" not in {s[1] for s in far} and {s[2] for s in far} == {remote.sender_id}


def test_a_put_of_the_session_hands_its_in_process_subscribers_the_message_itself_and_others_the_payload(bus_factory):
    """Publisher.put_decoded / put: a session whose only subscribers of a key take decoded messages
    (inline_local ones, a direct raw one with on_decoded) hands them the message object on the
    putting thread, never also through Zenoh; other sessions get the payload once.  A payload that
    would not decode the same (a NaN, written null) or a session with another subscriber of the key
    goes the whole way through Zenoh, so every receiver judges it as before."""
    runner, remote = bus_factory("runner"), bus_factory("watcher")
    typed: list = []
    bad: list = []
    raw: list = []
    runner.subscribe("/input", VectorStamped, lambda msg, sender: typed.append((msg, sender)), on_error=bad.append,
                     with_sender=True, inline_local=True)
    runner.subscribe_raw("/state", lambda data: raw.append(("bytes", data)), direct=True,
                         on_decoded=lambda msg, data: raw.append(("decoded", msg, data)))
    far: list = []
    remote.subscribe_raw("/input", far.append)
    wait_subscribed(runner, "/input")
    pub = runner.speaker("ros2_bridge/node").publisher("/input")
    msg = VectorStamped(Header(Time(1, 0)), Vector([0.5, -0.0]))
    pub.put_decoded(msg, encode(msg))
    assert len(typed) == 1 and typed[0][0] is msg  # the object itself, before put_decoded returned
    assert wait_until(lambda: len(far) == 1) and far[0] == encode(msg)
    nan = VectorStamped(Header(Time(2, 0)), Vector([math.nan]))
    pub.put(nan)  # null in the payload: decoded by the receiver, and refused, here as over the network
    assert wait_until(lambda: len(bad) == 1) and "invalid VectorStamped" in bad[0].reason
    state = VectorStamped(Header(Time(3, 0)), Vector([1.0]))
    runner.publisher("/state", latched=True).put(state)
    assert raw == [("decoded", state, encode(state))]
    time.sleep(0.2)
    assert len(typed) == 1 and len(raw) == 1  # nothing came twice through Zenoh
    # another subscriber of the key in the session: Zenoh delivers to each, once
    everything: list = []
    runner.subscribe_raw("/input", everything.append)
    third = VectorStamped(Header(Time(4, 0)), Vector([2.0]))
    pub.put_decoded(third, encode(third))
    assert wait_until(lambda: len(typed) == 2 and encode(third) in everything)
    assert typed[1][0] == third and typed[1][0] is not third and typed[1][1] == pub._sender_id
    time.sleep(0.2)
    assert len(typed) == 2 and everything.count(encode(third)) == 1


def test_put_if_heard_puts_for_a_subscriber_of_the_session_at_once_and_for_one_elsewhere_once_zenoh_matches(
        bus_factory):
    """put_if_heard: nobody subscribed, the message is only held as the latched value (a query gets
    it); a subscriber elsewhere gets the puts once Zenoh's matching listener has reported it (within
    the time its declaration takes to arrive); one of the session itself from the next put on."""
    runner, remote = bus_factory("runner"), bus_factory("listener")
    pub = runner.publisher("/clock_like", latched=True)
    assert pub.put_if_heard(VectorStamped(Header(Time(1, 0)), Vector([1.0]))) is False
    # held, and encoded for the query (asked again: the queryable's declaration may not have reached
    # the other session yet, on a loaded machine)
    got: list = []
    assert wait_until(lambda: got.append(remote.get_latched("/clock_like", VectorStamped, timeout=1.0)) or got[-1],
                      timeout=15)
    assert got[-1].header.stamp.sec == 1
    far: list = []
    remote.subscribe("/clock_like", VectorStamped, far.append)
    assert wait_until(lambda: pub.put_if_heard(VectorStamped(Header(Time(2, 0)), Vector([2.0]))), timeout=10)
    assert wait_until(lambda: any(m.header.stamp.sec == 2 for m in far))
    other = runner.publisher("/local_only")
    assert other.put_if_heard(VectorStamped(Header(Time(3, 0)), Vector([3.0]))) is False
    here: list = []
    runner.subscribe("/local_only", VectorStamped, here.append, inline_local=True)
    assert other.put_if_heard(VectorStamped(Header(Time(4, 0)), Vector([4.0]))) is True  # at once, no listener wait
    assert [m.header.stamp.sec for m in here] == [4]


def test_messages_on_several_keys_are_handled_in_the_order_they_were_sent(bus_factory):
    """subscribe_in_order: one sender's messages on two keys reach one handler thread in the order
    they were sent, whatever a slow handler does (a monitor must never see a trial's end before its
    last state); an undecodable message is dropped without ending that thread.  (Plain
    ``subscribe`` calls fail this: each key's callbacks run on a thread of their own.)"""
    a, b = bus_factory("a"), bus_factory("b")
    got: list[tuple[str, int]] = []

    def slow_state(m: VectorStamped) -> None:
        if m.header.stamp.sec % 7 == 0:
            time.sleep(0.002)  # the other key's messages keep coming meanwhile
        got.append(("state", m.header.stamp.sec))

    b.subscribe_in_order([("/state", VectorStamped, slow_state),
                          ("/mode_of", ModeRequest, lambda m: got.append(("mode", m.mode)))])
    wait_subscribed(a, "/state")
    wait_subscribed(a, "/mode_of")
    state, mode = a.publisher("/state"), a.publisher("/mode_of")
    sent = []
    for i in range(400):
        if i % 3 == 0:
            mode.put(ModeRequest(i % 250))
            sent.append(("mode", i % 250))
        else:
            state.put(VectorStamped(Header(Time(i, 0)), Vector([float(i)])))
            sent.append(("state", i))
        if i == 200:
            state.put_bytes(b"{garbage")
    assert wait_until(lambda: len(got) == len(sent), timeout=20)
    assert got == sent


def test_a_message_that_is_not_express_keeps_its_place_and_is_not_held_for_a_follower(bus_factory):
    """``express=False`` (a state's clock and tracker measurements, put just before the state): such
    messages ride with the next express one and keep the senders' order with it; one that nothing
    follows is sent all the same (Zenoh's sender is woken for it), not kept for a batch."""
    a, b = bus_factory("a"), bus_factory("b")
    got: list[tuple[str, int]] = []
    b.subscribe_in_order([("/clock_of", VectorStamped, lambda m: got.append(("clock", m.header.stamp.sec))),
                          ("/state", VectorStamped, lambda m: got.append(("state", m.header.stamp.sec)))])
    wait_subscribed(a, "/clock_of")
    wait_subscribed(a, "/state")
    clock, state = a.publisher("/clock_of", express=False), a.publisher("/state")
    sent = []
    for i in range(300):
        clock.put(VectorStamped(Header(Time(i, 0)), Vector([float(i)])))
        state.put(VectorStamped(Header(Time(i, 0)), Vector([float(i)])))
        sent += [("clock", i), ("state", i)]
    assert wait_until(lambda: len(got) == len(sent), timeout=20)
    assert got == sent
    clock.put(VectorStamped(Header(Time(1000, 0)), Vector([0.0])))  # alone: no express message follows
    assert wait_until(lambda: got[-1:] == [("clock", 1000)], timeout=5)


def test_subscribe_newest_gives_a_slow_consumer_the_newest_message_never_a_backlog(bus_factory):
    """subscribe_newest (a controller's odometry): messages that arrive while the handler runs
    replace each other, so the handler's next message is the newest one; bad ones go to on_error;
    closing the bus ends the subscription's thread."""
    a, b = bus_factory("a"), bus_factory("b")
    handled: list[int] = []
    bad: list = []
    first = threading.Event()

    def slow(msg: VectorStamped) -> None:
        handled.append(msg.header.stamp.sec)
        if len(handled) == 1:
            first.set()
            time.sleep(0.5)

    b.subscribe_newest("/state", VectorStamped, slow, on_error=bad.append, thread_name="newest_test")
    wait_subscribed(a, "/state")
    pub = a.publisher("/state")
    pub.put(VectorStamped(Header(Time(0, 0)), Vector([0.0])))
    assert first.wait(5.0)
    for i in range(1, 50):  # all while the handler sleeps on message 0
        pub.put(VectorStamped(Header(Time(i, 0)), Vector([float(i)])))
    assert wait_until(lambda: handled[-1:] == [49], timeout=5.0), handled
    assert handled == [0, 49]
    a.publisher("/state").put_bytes(b"{garbage")
    assert wait_until(lambda: len(bad) == 1) and "malformed JSON" in bad[0].reason
    b.close()
    assert wait_until(lambda: not any(t.name == "newest_test" for t in threading.enumerate()), timeout=5.0)


def _six_messages_then_a_request(a: Bus, b: Bus, handler, **subscribe) -> list[int]:
    """`handler` subscribed on b (with `subscribe`'s options) to /cmd and a service /mode_of there;
    then a puts six messages on /cmd and calls the service once: when b served it (monotonic ns)."""
    served: list[int] = []
    b.subscribe("/cmd", VectorStamped, handler, **subscribe)
    b.serve("/mode_of", ModeRequest, lambda req: (served.append(time.monotonic_ns()), ModeReply(True))[1])
    wait_subscribed(a, "/cmd")
    time.sleep(0.3)  # the queryable: Zenoh gives no matching status to wait for
    pub = a.publisher("/cmd")
    for i in range(6):
        pub.put(VectorStamped(Header(Time(i, 0)), Vector([float(i)])))
    assert a.call("/mode_of", ModeRequest(5), ModeReply, timeout=5.0).result
    return served


def test_arrival_stamps_keep_the_senders_order_however_late_the_handler_runs(bus_factory):
    """subscribe(..., arrival_clock=...): each message is stamped as it comes off the link, so
    messages put before a request of the same sender are stamped before the request is handled,
    although a slow handler takes them long after (what the Dubins maestro's stale rule needs)."""
    a, b = bus_factory("a"), bus_factory("b")
    handled: list[tuple[int, int]] = []  # (arrival stamp, time handled)

    def slow(msg: VectorStamped, arrival: int) -> None:
        time.sleep(0.05)
        handled.append((arrival, time.monotonic_ns()))

    served = _six_messages_then_a_request(a, b, slow, arrival_clock=time.monotonic_ns)
    assert wait_until(lambda: len(handled) == 6, timeout=10)
    assert all(arrival < served[0] for arrival, _ in handled)
    assert handled[-1][1] > served[0]  # the handler ran after the request: a stamp taken there would be later


def test_handled_on_the_network_thread_in_the_senders_order_with_its_requests(bus_factory):
    """subscribe(..., arrival_clock=..., on_network_thread=True): each message is stamped and
    handled on Zenoh's network thread as it comes off the link, so a request the sender makes after
    its messages is served only once they are handled (a lockstep runner's commands: no thread
    handoff, and the stale rule's order for free); without an arrival clock it is refused."""
    a, b = bus_factory("a"), bus_factory("b")
    handled: list[tuple[int, int, str]] = []  # (arrival stamp, time handled, thread)

    def slow(msg: VectorStamped, arrival: int) -> None:
        time.sleep(0.05)
        handled.append((arrival, time.monotonic_ns(), threading.current_thread().name))

    with pytest.raises(ValueError, match="arrival_clock"):
        b.subscribe("/cmd", VectorStamped, slow, on_network_thread=True)
    served = _six_messages_then_a_request(a, b, slow, arrival_clock=time.monotonic_ns, on_network_thread=True)
    assert len(handled) == 6  # all of them before the request's reply
    assert all(arrival < done < served[0] for arrival, done, _ in handled)
    assert not any(name.startswith("arrival:") for _, _, name in handled)  # no thread of the subscription's
    assert [arrival for arrival, _, _ in handled] == sorted(arrival for arrival, _, _ in handled)


def test_namespaces_keep_trials_apart(bus_factory):
    pub1, pub2 = bus_factory("r", "team1"), bus_factory("r", "team2")
    sub1 = bus_factory("c", "team1")
    got = []
    sub1.subscribe("/state", VectorStamped, got.append)
    wait_subscribed(pub1, "/state")
    pub2.publisher("/state").put(VectorStamped(Header(Time(2, 0)), Vector([2.0])))
    pub1.publisher("/state").put(VectorStamped(Header(Time(1, 0)), Vector([1.0])))
    assert wait_until(lambda: got)
    time.sleep(0.2)
    assert [m.header.stamp.sec for m in got] == [1]


def test_latched_topic_answers_late_joiners(bus_factory):
    a = bus_factory("a")
    pub = a.publisher("/dynamaestro/probleminstance_JSON", latched=True)
    from fmrc.msgs import ProblemInstanceJSON

    pub.put(ProblemInstanceJSON(Time(5, 6), '{"version": 0}'))
    late = bus_factory("late")
    # the router tells the late session's queries of `a`'s queryable once it has `a`'s declaration: a
    # moment after `a` declared it, longer on a loaded machine (a query before that has nobody to ask)
    got: list = []
    assert wait_until(lambda: got.append(late.get_latched("/dynamaestro/probleminstance_JSON", ProblemInstanceJSON,
                                                          timeout=0.5)) or got[-1] is not None, timeout=15.0)
    assert got[-1] == ProblemInstanceJSON(Time(5, 6), '{"version": 0}')
    assert late.get_latched("/nothing/here", ProblemInstanceJSON, timeout=0.5) is None


def test_service_typed_request_reply_and_errors(bus_factory):
    server, client = bus_factory("server"), bus_factory("client")
    seen, bad = [], []

    def handler(req: ModeRequest) -> ModeReply:
        seen.append(req.mode)
        if req.mode == 99:
            raise RuntimeError("boom")
        return ModeReply(req.mode == 4)

    server.serve("/dynamaestro/mode", ModeRequest, handler, on_error=bad.append)
    time.sleep(0.3)
    assert client.call("/dynamaestro/mode", ModeRequest(4), ModeReply).result is True
    assert client.call("/dynamaestro/mode", ModeRequest(5), ModeReply).result is False
    with pytest.raises(BusError, match="service failed: boom"):
        client.call("/dynamaestro/mode", ModeRequest(99), ModeReply)
    with pytest.raises(BusError, match="refused"):
        client.call("/dynamaestro/mode", {"mode": "four"}, ModeReply)
    assert bad and "invalid ModeRequest" in bad[0].reason
    with pytest.raises(BusError, match="no answer"):
        client.call("/nobody/home", ModeRequest(4), ModeReply, timeout=0.5)
    assert seen == [4, 5, 99]


def test_liveliness_lists_nodes_and_fmrc_nodes_cli(bus_factory, router):
    runner = bus_factory("dynamaestro", "team1")
    observer = bus_factory("observer")
    assert wait_until(lambda: observer.is_alive("team1/dynamaestro"))
    out = subprocess.run([sys.executable, "-m", "fmrc", "nodes", "--connect", router], capture_output=True,
                         text=True, timeout=60, cwd=REPO)
    assert out.returncode == 0, out.stderr
    assert any(line.startswith("team1/dynamaestro/") for line in out.stdout.splitlines())
    runner.close()
    assert wait_until(lambda: not observer.is_alive("team1/dynamaestro"))


def test_join_failure_is_a_clear_error(endpoint):
    from fmrc.bus import Bus

    with pytest.raises(BusError, match="cannot join the bus"):
        Bus(BusConfig(connect=[endpoint]), "lonely")  # nobody listens on this free port


def test_fmrc_echo_prints_the_messages_on_a_key(bus_factory, router):
    proc = subprocess.Popen([sys.executable, "-m", "fmrc", "echo", "/state", "--count", "2", "--connect", router,
                             "--namespace", "team1"], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            cwd=REPO)
    pub = bus_factory("runner", "team1").publisher("/state")
    other = bus_factory("runner", "team2").publisher("/state")
    deadline = time.monotonic() + 30
    k = 0
    while proc.poll() is None and time.monotonic() < deadline:
        other.put(VectorStamped(Header(Time(99, 0)), Vector([9.0])))  # another namespace: not shown
        pub.put(VectorStamped(Header(Time(k, 0)), Vector([float(k)])))
        k += 1
        time.sleep(0.2)
    out, err = proc.communicate(timeout=10)
    assert proc.returncode == 0, err
    lines = [json.loads(line) for line in out.splitlines()]
    assert len(lines) == 2 and all(line["header"]["stamp"]["sec"] != 99 for line in lines)


def test_messages_and_requests_carry_their_senders_identity(bus_factory):
    import threading

    from fmrc.msgs import ModeReply, ModeRequest

    a, b = bus_factory("alice"), bus_factory("bob")
    got, seen = [], threading.Event()
    b.subscribe("/x", ModeRequest, lambda m, s: (got.append(("topic", m.mode, s)), seen.set()), with_sender=True)
    b.serve("/svc", ModeRequest, lambda r, s: (got.append(("service", r.mode, s)), ModeReply(True))[1],
            with_sender=True)
    wait_subscribed(a, "/x")
    time.sleep(0.3)  # the queryable: Zenoh gives no matching status to wait for
    a.publisher("/x").put(ModeRequest(3))
    assert seen.wait(3)
    assert a.call("/svc", ModeRequest(1), ModeReply).result
    assert got == [("topic", 3, a.sender_id), ("service", 1, a.sender_id)]
    assert a.sender_id.startswith("alice/") and a.sender_id in a.alive_nodes()


def test_watch_nodes_sees_a_node_come_and_go(bus_factory, router):
    import threading

    watcher = bus_factory("watcher")
    changes, gone = [], threading.Event()

    def on_change(node, alive):
        changes.append((node, alive))
        if not alive:
            gone.set()

    watcher.watch_nodes(on_change)
    other = Bus(BusConfig(connect=[router]), "short_lived")
    sender = other.sender_id
    deadline = time.monotonic() + 3
    while (sender, True) not in changes and time.monotonic() < deadline:
        time.sleep(0.05)
    other.close()
    assert gone.wait(3), changes
    assert (watcher.sender_id, True) in changes and (sender, True) in changes and (sender, False) in changes



def test_a_speaker_is_a_second_identity_on_one_session_seen_in_the_session_and_beyond(bus_factory):
    """What the ROS 2 bridge hosted in a runner relies on: a speaker's puts and calls carry its own
    identity, reach the session's own subscribers and services in the process, and its token comes
    and goes for this session's watchers and another's."""
    import threading

    from fmrc.msgs import ModeReply, ModeRequest

    runner, other = bus_factory("runner"), bus_factory("other")
    got, seen = [], threading.Event()
    runner.subscribe("/x", ModeRequest, lambda m, s: (got.append(("topic", m.mode, s)), seen.set()), with_sender=True)
    runner.serve("/svc", ModeRequest, lambda r, s: (got.append(("service", r.mode, s)), ModeReply(True))[1],
                 with_sender=True)
    changes: dict[str, list] = {"runner": [], "other": []}
    for name, bus in (("runner", runner), ("other", other)):
        bus.watch_nodes(lambda node, alive, name=name: changes[name].append((node, alive)))
    speaker = runner.speaker("ros2_bridge/ic_controller")
    who = speaker.sender_id
    assert who.startswith("ros2_bridge/ic_controller/") and who != runner.sender_id
    speaker.publisher("/x").put(ModeRequest(3))
    assert seen.wait(3)
    assert speaker.call("/svc", ModeRequest(1), ModeReply).result
    assert got == [("topic", 3, who), ("service", 1, who)]
    assert wait_until(lambda: who in other.alive_nodes())
    speaker.close()
    assert wait_until(lambda: all((who, False) in seen_by for seen_by in changes.values())), changes
    assert all((who, True) in seen_by for seen_by in changes.values())
    # the session itself stays (a liveliness query can come back empty on a loaded machine: ask again)
    assert wait_until(lambda: runner.sender_id in (alive := other.alive_nodes()) and who not in alive, timeout=15)

# -- limits (docs/protocol.md, "Limits") -----------------------------------------------
STATE = b'{"header": {"stamp": {"sec": 0, "nanosec": 0}, "frame_id": "map"}, "v": {"point": [1.0]}}'


@pytest.mark.parametrize("payload, reason", [
    (b'{"header": {"stamp": {"sec": 0, "nanosec": 0}}, "v": {"point": [1.0]}, "v": {"point": [2.0]}}',
     "same key twice"),
    (b'{"header": {"stamp": {"sec": 0, "nanosec": 0, "sec": 5}}, "v": {"point": [1.0]}}', "same key twice"),
    (b'{"header": {"stamp": {"sec": 0, "nanosec": 0, "s\\u0065c": 5}}, "v": {"point": [1.0]}}', "same key twice"),
    # a string with an escaped quote before a colon: the count without strings, not of '":'
    (b'{"header": {"stamp": {"sec": 0, "nanosec": 0}, "frame_id": "c", "frame_id": "a\\":b"}, "v": {"point": [1.0]}}',
     "same key twice"),
    # whitespace before the colon; a repeat after a thousand numbers
    (b'{"header": {"stamp": {"sec" : 0, "nanosec": 0, "sec"\n:5}}, "v": {"point": [1.0]}}', "same key twice"),
    (b'{"header": {"stamp": {"sec": 0, "nanosec": 0}}, "v": {"point": [' + b"0.5," * 1000 + b'1]}, "header": {}}',
     "same key twice"),
    (b'{"header": ' + b"[" * 1000 + b"]" * 1000 + b', "v": {"point": [1.0]}}', "nested deeper than 32"),
    (b'{"header": ' + b"[" * 100_000 + b"]" * 100_000 + b', "v": {"point": [1.0]}}', "nested deeper than 32"),
    (b'{"v": {"point": [' + b"1.0," * 3_000_000 + b'1.0]}}', "over the limit of 8388608 bytes"),
])
def test_codec_limits_are_decode_errors(payload, reason):
    with pytest.raises(DecodeError, match=reason):
        decode(payload, VectorStamped)


def test_codec_limits_do_not_refuse_what_is_inside_strings():
    # brackets, colons and quotes inside strings are neither nesting nor keys
    tricky = b'{"header": {"stamp": {"sec": 0, "nanosec": 0}, "frame_id": "{[[:\\"{:}\\"]]"}, "v": {"point": [1.0]}}'
    assert decode(tricky, VectorStamped).header.frame_id == '{[[:"{:}"]]'
    plain = b'{"header": {"stamp": {"sec": 0, "nanosec": 0}, "frame_id": "a:b:{}:"}, "v": {"point": [1.0]}}'
    assert decode(plain, VectorStamped).header.frame_id == "a:b:{}:"  # colons in a string without escapes
    deep_but_allowed = b'{"header": {"stamp": {"sec": 0, "nanosec": 0}}, "v": {"point": [1.0]}, "x": ' + \
        b"[" * 29 + b"]" * 29 + b"}"
    assert decode(deep_but_allowed, VectorStamped).v.point == [1.0]
    assert decode(b'{"v": {"point": [' + b"0.5," * 100_000 + b'0.5]}, "header": {"stamp": {"sec": 1, "nanosec": 0}}}',
                  VectorStamped).header.stamp.sec == 1
    # one key name in two objects is no repeat; a value string spelled as a key name is no key
    from fmrc.domains.dubins_traffic.messages import Twist

    twist = decode(b'{"linear": {"x": 0.5, "y": 0, "z": 0}, "angular": {"x": 0, "y": 0, "z": -1}}', Twist)
    assert twist.linear.x == 0.5 and twist.angular.z == -1
    named = b'{"header": {"stamp": {"sec": 0, "nanosec": 0}, "frame_id": "sec"}, "v": {"point": [1.0]}}'
    assert decode(named, VectorStamped).header.frame_id == "sec"


def test_a_shape_that_passed_the_key_check_lets_no_duplicate_key_through_later():
    """The duplicate-key check keeps the skeletons of the texts that passed (brackets, colons,
    commas, where each string is, every string): each text below is checked after a valid one of
    the same look, and a text that was not JSON must not have been kept for a valid one."""
    from fmrc.bus import codec
    from fmrc.domains.dubins_traffic.messages import Twist

    codec._passed.clear()
    good = b'{"linear": {"x": 0.5, "y": 0, "z": 0}, "angular": {"x": 0, "y": 0, "z": -1}}'  # names repeat
    assert decode(good, Twist).linear.x == 0.5
    assert len(codec._passed) == 1
    assert decode(good.replace(b"0.5", b"-2.25e-3"), Twist).linear.x == -2.25e-3  # other numbers: one lookup
    assert len(codec._passed) == 1
    for dup in (b'{"linear": {"x": 0.5, "x": 0, "z": 0}, "angular": {"x": 0, "y": 0, "z": -1}}',
                b'{"linear": {"x": 0.5, "y": 0, "z": 0}, "linear": {"x": 0, "y": 0, "z": -1}}',
                b'{"linear": {"x": 0.5, "y": 0, "z": 0, "angular": {"x": 0, "y": 0}, "z": -1}}'):
        with pytest.raises(DecodeError, match="same key twice"):
            decode(dup, Twist)
    # a key and a value swapped keep the strings' order but not their places
    codec._passed.clear()
    decode(b'{"linear": {"x": "x", "y": 0, "z": 0}, "angular": {"x": 0, "y": 0, "z": 0}}', dict)
    with pytest.raises(DecodeError, match="same key twice"):
        decode(b'{"linear": {"x": 0, "x": "y", "z": 0}, "angular": {"x": 0, "y": 0, "z": 0}}', dict)
    # not JSON, a key twice: refused as malformed and not kept, so the valid text of its look is refused too
    codec._passed.clear()
    with pytest.raises(DecodeError, match="malformed"):
        decode(b'{"a": 1, "a": 2 3}', dict)
    assert not codec._passed
    with pytest.raises(DecodeError, match="same key twice"):
        decode(b'{"a": 1, "a": 2}', dict)
    # what passed at one depth limit does not pass at a lower one
    deep = b'{"a": [[[[1]]]]}'
    codec.check_structure(deep)
    with pytest.raises(DecodeError, match="nested deeper than 3"):
        codec.check_structure(deep, max_depth=3)
    # a sender of ever new shapes costs the full check each time, and the kept skeletons stay bounded
    codec._passed.clear()
    for k in range(2000):
        decode(b'{"k%d": {"x": 1, "y": 2}, "p": {"x": 1, "y": 2}}' % k, dict)
    assert codec._passed.size <= codec._passed.limit and len(codec._passed) == 2000
    big = b'{"v": [' + b'{"x": 1, "y": 2},' * 300_000 + b'{"x": 1}]}'
    for _ in range(4):
        decode(big.replace(b'"v"', b'"v%d"' % _), dict)
    assert codec._passed.size <= codec._passed.limit and len(codec._passed) <= 3


def test_oversized_deep_and_duplicate_payloads_reach_on_error_and_services_reply_errors(bus_factory):
    a, b = bus_factory("a"), bus_factory("b")
    got, bad = [], []
    b.subscribe("/state", VectorStamped, got.append, on_error=bad.append)
    bad_requests = []
    b.serve("/svc", ModeRequest, lambda r: ModeReply(True), on_error=bad_requests.append)
    wait_subscribed(a, "/state")
    time.sleep(0.3)  # the queryable: Zenoh gives no matching status to wait for
    raw = a.publisher("/state")
    raw.put_bytes(b'{"pad": "' + b"x" * (9 << 20) + b'"}')
    raw.put_bytes(b'{"header": ' + b"[" * 1000 + b"]" * 1000 + b"}")
    raw.put_bytes(b'{"header": {"stamp": {"sec": 0, "nanosec": 0}}, "v": {"point": [1.0]}, "v": {"point": [2.0]}}')
    raw.put_bytes(STATE)
    assert wait_until(lambda: len(bad) == 3 and len(got) == 1, timeout=15), (got, [x.reason for x in bad])
    reasons = [x.reason for x in bad]
    assert "over the limit" in reasons[0] and bad[0].payload == b"" and bad[0].sender == a.sender_id
    assert "nested deeper" in reasons[1] and "same key twice" in reasons[2]
    # a mode request nested 1000 deep, duplicated or oversized gets an error reply, not silence
    for request, reason in ((b'{"mode": ' + b"[" * 1000 + b"]" * 1000 + b"}", "nested deeper"),
                            (b'{"mode": 4, "mode": 5}', "same key twice"),
                            (b'{"mode": 4, "pad": "' + b"x" * (9 << 20) + b'"}', "over the limit")):
        with pytest.raises(BusError, match=reason):
            a.call("/svc", msgspec_raw(request), ModeReply, timeout=10)
    assert len(bad_requests) == 3
    assert a.call("/svc", ModeRequest(4), ModeReply).result is True


def msgspec_raw(data: bytes):
    import msgspec

    return msgspec.Raw(data)  # sent as it is: Bus.call encodes its request with the codec


# -- the router, `fmrc run` and the endpoint it serves -------------------------------
def _run_argv(hub, results, *extra):
    return [sys.executable, "-m", "fmrc", "run", "integrator-chains", "--listen", hub, "--results", str(results),
            *extra]


def test_fmrc_run_refuses_an_endpoint_that_is_already_served(tmp_path):
    from fmrc.bus import free_tcp_endpoint, wait_for_endpoint
    from fmrc.launch import stop_process

    from .conftest import start

    hub = free_tcp_endpoint()
    first = start(_run_argv(hub, tmp_path / "first.json", "--controller", "none"), tmp_path / "first.log")
    try:
        assert wait_for_endpoint(hub, timeout=30)
        assert wait_until(lambda: any("dynamaestro/" in n for n in _nodes(hub)), timeout=30)
        second = subprocess.run(_run_argv(hub, tmp_path / "second.json", "--controller", "reference"),
                                capture_output=True, text=True, timeout=60, cwd=REPO)
        assert second.returncode == 2, second.stderr
        assert f"{hub} is already served" in second.stderr and "fmrc_router/" in second.stderr
        assert "dynamaestro/" in second.stderr, second.stderr
        assert not (tmp_path / "second.json").exists()
        # the first session is untouched: still one runner, and it still serves
        assert [n for n in _nodes(hub) if n.startswith("dynamaestro/")].__len__() == 1
        assert first.poll() is None
        # `fmrc nodes` shows the same holders
        assert any(n.startswith("fmrc_router/") for n in _nodes(hub))
    finally:
        stop_process(first, grace=5)
    # something that is not an fmrc bus holds the port: refused too, and said so
    import socket

    with socket.socket() as squatter:
        squatter.bind(("127.0.0.1", 0))
        squatter.listen()
        port = squatter.getsockname()[1]
        out = subprocess.run(_run_argv(f"tcp/127.0.0.1:{port}", tmp_path / "third.json"), capture_output=True,
                             text=True, timeout=60, cwd=REPO)
    assert out.returncode == 2 and "already served" in out.stderr and "no fmrc node" in out.stderr, out.stderr


def _nodes(hub: str, *extra: str) -> list[str]:
    out = subprocess.run([sys.executable, "-m", "fmrc", "nodes", "--connect", hub, *extra], capture_output=True,
                         text=True, timeout=60, cwd=REPO)
    return out.stdout.split()


@pytest.mark.long
def test_zenoh_config_reaches_the_router_of_fmrc_run(tmp_path):
    """An authenticated configuration: the router, every node and the controller use it; a node
    without the credentials cannot join."""
    from fmrc.bus import free_tcp_endpoint

    (tmp_path / "users.txt").write_text("fmrc:s3cret\n")
    conf = tmp_path / "auth.json5"
    conf.write_text('{ mode: "client", scouting: { multicast: { enabled: false } }, transport: { auth: { usrpwd: '
                    '{ user: "fmrc", password: "s3cret", dictionary_file: "%s" } } } }' % (tmp_path / "users.txt"))
    trialconf = tmp_path / "trials.json"
    # realizable instances (never decided and ended at once) that last long enough for the checks below
    trialconf.write_text(json.dumps({"version": 0, "duration_bounds": [8, 10], "unrealizable_ratio": 0}))
    hub, results = free_tcp_endpoint(), tmp_path / "results.json"
    proc = subprocess.Popen(_run_argv(hub, results, "--controller", "reference", "--trials", "2", "--trialconf",
                                      str(trialconf), "--zenoh-config", str(conf)),
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, cwd=REPO)
    try:
        assert wait_until(lambda: any(n.startswith("dynamaestro/") for n in _nodes(hub, "--zenoh-config", str(conf))),
                          timeout=60)
        intruder = subprocess.run([sys.executable, "-m", "fmrc", "nodes", "--connect", hub], capture_output=True,
                                  text=True, timeout=60, cwd=REPO)
        assert intruder.returncode == 2 and "cannot join the bus" in intruder.stderr, intruder
        out, err = proc.communicate(timeout=120)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode == 0, err
    assert len(json.loads(results.read_text())["trials"]) == 2


@pytest.mark.long
def test_the_session_ends_with_a_clear_message_when_its_router_dies(tmp_path):
    import psutil

    from fmrc.bus import free_tcp_endpoint
    from fmrc.bus.session import nodes_at

    hub = free_tcp_endpoint()
    proc = subprocess.Popen(_run_argv(hub, tmp_path / "r.json", "--controller", "reference", "--trials", "1000"),
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, cwd=REPO)
    try:
        # the runner and the controller are up (the fmrc_* tokens are the router's and the launcher's)
        assert wait_until(lambda: len([n for n in _nodes(hub) if not n.startswith("fmrc_")]) >= 2, timeout=60)
        children = psutil.Process(proc.pid).children()
        router = next(c for c in children if "router" in c.cmdline())
        router.kill()
        out, err = proc.communicate(timeout=30)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode == 1 and "the router exited mid-session" in err, err
    _, alive = psutil.wait_procs(children, timeout=5)
    assert not [p for p in alive if p.is_running()], alive
    assert nodes_at(hub) is None


def test_a_frozen_peer_is_seen_gone_within_about_a_second_and_does_not_block_publishers(bus_factory, router):
    """The embedded lease (1 s) and BLOCK wait (250 ms), between peers as `fmrc run` starts them: a
    SIGSTOPped subscriber's token goes away and a reliable BLOCK publisher keeps going."""
    import os
    import signal
    import threading

    from .conftest import start

    peer = ["tcp/127.0.0.1:0"]
    frozen = start([sys.executable, "-c", "import time\nfrom fmrc.bus import Bus, BusConfig\n"
                    f"b = Bus(BusConfig(connect=['{router}'], listen={peer!r}), 'bystander')\n"
                    "b.subscribe_raw('/state', lambda d: None)\ntime.sleep(600)"])
    runner = Bus(BusConfig(connect=[router], listen=peer), "runner")
    try:
        watcher = bus_factory("watcher")
        gone = threading.Event()
        watcher.watch_nodes(lambda n, alive: n.startswith("bystander/") and not alive and gone.set())
        assert wait_until(lambda: watcher.is_alive("bystander"), timeout=30)
        pub = runner.publisher("/state")
        time.sleep(1.0)  # the peers link to each other
        os.kill(frozen.pid, signal.SIGSTOP)
        stopped = time.monotonic()
        data = STATE * 20
        while not gone.is_set() and time.monotonic() - stopped < 10:
            pub.put_bytes(data)  # fills the frozen subscriber's queue: BLOCK must not hold for long
        # Zenoh's default lease would take 10 s (and a blocked put 5 s each); the embedded 1 s lease
        # about one second
        assert gone.is_set(), "the frozen node's token is still there 10 s later"
        assert time.monotonic() - stopped < 5.0, "seen gone only after Zenoh's default lease"
        t0 = time.monotonic()
        for _ in range(1000):
            pub.put_bytes(data)
        assert time.monotonic() - t0 < 4.0
    finally:
        runner.close()
        os.kill(frozen.pid, signal.SIGKILL)
        frozen.wait()


def test_the_runner_records_inputs_over_the_limits_as_malformed_and_answers_such_requests(router, bus_factory,
                                                                                           tmp_path):
    from fmrc.domains.integrator_chains.protocol import INPUT, INSTANCE, MODE
    from fmrc.launch import stop_process
    from fmrc.msgs import ProblemInstanceJSON
    from fmrc.results import load

    from .conftest import start

    results = tmp_path / "results.json"
    proc = start([sys.executable, "-m", "fmrc", "node", "dynamaestro", "--connect", router, "--trials", "1",
                  "--seed", "3", "--results", str(results)], tmp_path / "runner.log")
    try:
        ctl = bus_factory("limits_controller")
        instances = []
        ctl.subscribe(INSTANCE, ProblemInstanceJSON, instances.append)
        raw = ctl.publisher(INPUT)

        def ready():
            try:
                return ctl.call(MODE, ModeRequest(4), ModeReply, timeout=2).result
            except BusError:
                return False

        assert wait_until(ready, timeout=30), (tmp_path / "runner.log").read_text()
        with pytest.raises(BusError, match="nested deeper"):
            ctl.call(MODE, msgspec_raw(b'{"mode": ' + b"[" * 1000 + b"]" * 1000 + b"}"), ModeReply, timeout=5)
        with pytest.raises(BusError, match="same key twice"):
            ctl.call(MODE, msgspec_raw(b'{"mode": 4, "mode": 5}'), ModeReply, timeout=5)
        assert ctl.call(MODE, ModeRequest(5), ModeReply).result is True  # START
        assert wait_until(lambda: instances, timeout=10)
        raw.put_bytes(b'{"pad": "' + b"x" * (9 << 20) + b'"}')
        raw.put_bytes(b'{"header": ' + b"[" * 1000 + b"]" * 1000 + b', "v": {"point": []}}')
        raw.put_bytes(b'{"header": {"stamp": {"sec": 0, "nanosec": 0}}, "v": {"point": [1.0]}, "v": {"point": []}}')
        time.sleep(1.0)
        raw.put(VectorStamped(Header(instances[0].stamp), Vector([])))  # "unrealizable": the trial ends
        proc.wait(timeout=30)
    finally:
        stop_process(proc, grace=5)
    trial = load(results)["trials"][0]
    assert trial["rejected_input_counts"].get("malformed") == 3, trial["rejected_input_counts"]
    details = " | ".join(r["detail"] for r in trial["rejected_inputs"])
    for reason in ("over the limit of 8388608 bytes", "nested deeper than 32", "same key twice"):
        assert reason in details, details


GIL_HOG = """
import sys, random, time
from fmrc.bus import Bus, BusConfig
from fmrc.domains.integrator_chains.messages import VectorStamped
bus = Bus(BusConfig(connect=[sys.argv[1]]), "gil_hog")
got = []
if sys.argv[3] == "newest":  # the Dubins SDK's odometry: only the newest message is kept for the policy
    bus.subscribe_newest("state", VectorStamped, got.append)
else:  # the integrator chains' SDK's states
    bus.subscribe("state", VectorStamped, got.append)
big = [random.random() for _ in range(3_000_000)]
print("ready", flush=True)
sys.stdin.readline()
began = time.monotonic()
while time.monotonic() - began < 2.0:
    sorted(big)  # one C call that holds the GIL, as a policy's solver may
print("hogged", round(time.monotonic() - began, 1), flush=True)
deadline = time.monotonic() + 10
while (not got or got[-1].header.stamp.sec < int(sys.argv[2]) - 1) and time.monotonic() < deadline:
    time.sleep(0.05)
print("got", len(got), "last", got[-1].header.stamp.sec if got else None, flush=True)
bus.close()
"""


@pytest.mark.parametrize("subscription", ["plain", "newest"])
def test_a_subscriber_whose_policy_holds_the_gil_for_seconds_keeps_its_link_and_every_message(bus_factory, router,
                                                                                              tmp_path, subscription):
    """fmrc's lease is 1 s: a session whose network thread stalls that long is dropped.  A plain
    subscription (zenoh-python's handoff to a thread of the subscriber's) never needs the GIL on
    that thread, so a controller busy in a C call for 2 s stays on the bus and misses nothing; nor
    does `subscribe_newest` (Zenoh's ring of one), whose policy then gets the newest message."""
    count = 100
    pub_bus = bus_factory("gil_test_publisher")
    events: list[tuple[str, bool]] = []
    pub_bus.watch_nodes(lambda node, alive: events.append((node, alive)))
    script = tmp_path / "hog.py"
    script.write_text(GIL_HOG)
    proc = subprocess.Popen([sys.executable, str(script), router, str(count), subscription], stdin=subprocess.PIPE,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, cwd=REPO)
    try:
        assert proc.stdout.readline().strip() == "ready", proc.stderr.read()
        wait_subscribed(pub_bus, "state")
        pub = pub_bus.publisher("state")
        proc.stdin.write("go\n")
        proc.stdin.flush()
        for k in range(count):  # 50 Hz for 2 s, while the subscriber holds the GIL
            pub.put(VectorStamped(Header(Time(k, 0)), Vector([float(k)])))
            time.sleep(0.02)
        out, err = proc.communicate(timeout=60)
    finally:
        if proc.poll() is None:
            proc.kill()
    hogged = [float(line.split()[1]) for line in out.splitlines() if line.startswith("hogged ")]
    assert hogged and hogged[0] >= 2.0 and f"last {count - 1}" in out, (out, err)
    if subscription == "plain":
        assert f"got {count} " in out, (out, err)
    assert [alive for node, alive in events if node.startswith("gil_hog/")].count(True) == 1, events  # never rejoined
