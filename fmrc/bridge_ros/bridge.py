"""The bridge node: every key of a domain's protocol table that the controller sends or receives,
relayed between Zenoh and ROS 2 under the reference's ROS names.

Generated from the table, entry by entry:
- a topic the controller receives (instance, state, labels, clock, odom, ...): Zenoh subscriber ->
  ROS publisher; latched keys are ``transient_local`` (a late ROS node gets the last message; the
  bridge also asks the runner for it: as a process when it starts, hosted when a ROS node first
  subscribes the topic, see ``_listen``), all trial data is reliable;
- a topic the controller sends (input, Twist, ...): ROS subscription -> Zenoh publisher;
- a service the controller calls (``/dynamaestro/mode``): ROS service -> Zenoh query, the runner's
  reply back as the ROS response; a service the controller would serve: Zenoh queryable -> ROS client.
Keys of other roles (the organiser's mode service, the monitor's reports) are not bridged: a ROS
controller reaches exactly what a Zenoh controller may reach.

Identity: the bridge's own liveliness token (``ros2_bridge/<pid>@<host>``) is listed by
`fmrc nodes`.  What the ROS controller sends goes out on a second Zenoh session named after the
ROS node (``ros2_bridge/<ros node>/<pid>@<host>``), opened when that node first speaks: the runner
records that identity as the trial's controller, so a trial played behind the bridge says so and
names the ROS node.  When the ROS controller leaves the ROS graph (no publisher on the controller's
topics, no client of its service for LEFT_AFTER_S) or the bridge itself dies, that session and its
token go away and the runner ends the trial as ``controller_lost``, as for a Zenoh controller.

The bridge forwards and never judges: a ROS message becomes the same JSON a Zenoh controller would
send (a NaN becomes null), and the runner rejects and records it as it would over Zenoh.
"""

from __future__ import annotations

import logging
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import msgspec
import rclpy
from rclpy.event_handler import PublisherEventCallbacks
from rclpy.executors import Executor, ExternalShutdownException, SingleThreadedExecutor
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

from ..bus import Bus, BusConfig, BusError, Publisher, Speaker, encode
from ..domains.spec import Domain, ProtocolEntry
from ..events import LogLimiter
from .cdr import CdrError
from .objects import from_ros, to_ros
from .types import Crossing, crossing

log = logging.getLogger("fmrc.bridge_ros")

CONTROLLER = "controller"
GRAPH_POLL_S = 0.25
LEFT_AFTER_S = 0.5  # a ROS controller absent from the graph this long has left
DEPTH = 100  # reliable, volatile trial data: a burst is queued, not dropped

LATCHED_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=1, reliability=ReliabilityPolicy.RELIABLE,
                         durability=DurabilityPolicy.TRANSIENT_LOCAL)
STREAM_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=DEPTH, reliability=ReliabilityPolicy.RELIABLE,
                        durability=DurabilityPolicy.VOLATILE)
EXECUTORS = ("events", "single")


def make_executor(kind: str = "events") -> Executor:
    """``events``: rclpy's EventsExecutor (C++, woken by each event: a message is handled as it
    arrives, tools/bench/ros2_bridge.py measures how much sooner); ``single``: the
    SingleThreadedExecutor, which rebuilds a wait set and walks every entity in Python per wake-up."""
    if kind == "events":
        try:
            from rclpy.experimental import EventsExecutor
        except ImportError:  # an rclpy older than Jazzy's
            log.warning("this rclpy has no EventsExecutor: the bridge spins a SingleThreadedExecutor")
        else:
            return EventsExecutor()
    elif kind != "single":
        raise ValueError(f"executor {kind!r}: one of {', '.join(EXECUTORS)}")
    return SingleThreadedExecutor()


@dataclass(frozen=True)
class Link:
    """One bridged key: the entry, its key (``<car>`` filled in), its ROS name and crossing."""

    entry: ProtocolEntry
    key: str
    ros_name: str
    crossing: Crossing


def ros_name(key: str, namespace: str) -> str:
    """The reference's ROS name of a key: ``state`` -> ``/state``, or ``/team1/state`` in a namespace."""
    ns = namespace.strip("/")
    return "/" + (f"{ns}/" if ns else "") + key


def links(domain: Domain, namespace: str = "", cars: tuple[str, ...] = ("ego",)) -> list[Link]:
    """The keys of ``domain`` a controller sends or receives, one link per key (per car for ``<car>``)."""
    out = []
    for entry in domain.protocol:
        if CONTROLLER not in entry.senders and CONTROLLER not in entry.receivers:
            continue
        cross = crossing(entry)
        for key in ([entry.key.replace("<car>", car) for car in cars] if "<car>" in entry.key else [entry.key]):
            out.append(Link(entry, key, ros_name(key, namespace), cross))
    return out


class Bridge:
    """The bridge of one domain.  Without ``bus`` it opens a Zenoh session of its own (`fmrc bridge
    ros2`, a process beside the runner, possibly on another machine); with ``bus`` it is hosted on
    that session, the runner's (`fmrc node <runner> --ros2`): the runner's puts reach the bridge and
    the bridge's reach the runner inside the process, so a step costs the two DDS hops only."""

    def __init__(self, domain: Domain, bus_config: BusConfig, cars: tuple[str, ...] = ("ego",),
                 node_name: str = "ros2_bridge", executor: str = "events", bus: Bus | None = None) -> None:
        self.domain, self.bus_config, self.node_name = domain, bus_config, node_name
        self.executor = make_executor(executor)  # made first: a bad choice fails before any session opens
        self.links = links(domain, bus_config.namespace, cars)
        self.counts = {"to_ros": 0, "to_zenoh": 0, "bad_from_zenoh": 0, "bad_from_ros": 0, "service_calls": 0,
                       "service_failures": 0}
        self._lock = threading.Lock()  # the controller's identity: opened, used and closed by several threads
        self._controller_speaker: Speaker | None = None
        self._controller_pubs: dict[str, Publisher] = {}
        self._generation = 0
        self._publishers: dict[str, Any] = {}
        self._latched_lock = threading.RLock()  # _listen hands a latched message on under it, via _to_ros
        self._unheard: dict[str, tuple[Link, bytes]] = {}  # latched messages no ROS node subscribed to yet
        self._heard: dict[str, int] = {}  # the ROS subscribers of each topic the bridge publishes
        self._listening: dict[str, int] = {}  # the keys subscribed on Zenoh: messages received on each
        self._absent_since: float | None = None
        self._limiter = LogLimiter()
        ns = bus_config.namespace.strip("/")
        self.node = rclpy.create_node(node_name, namespace="/" + ns if ns else "/")
        self.hosted = bus is not None
        self.bus = bus if bus is not None else Bus(bus_config, node_name)
        # hosted, the bridge's own liveliness token (`fmrc nodes`) is a second identity on the runner's session
        self.identity: Speaker | None = self.bus.speaker(node_name) if self.hosted else None
        self.sender_id = self.identity.sender_id if self.identity is not None else self.bus.sender_id
        for link in self.links:
            entry = link.entry
            if entry.service and CONTROLLER in entry.senders:
                self.node.create_service(link.crossing.ros_cls, link.ros_name,
                                         lambda req, resp, lk=link: self._call_runner(lk, req, resp))
            elif entry.service:
                self._serve_for_ros(link)
            elif CONTROLLER in entry.senders:
                self.node.create_subscription(link.crossing.ros_cls, link.ros_name,
                                              lambda msg, lk=link: self._to_zenoh(lk, msg), STREAM_QOS,
                                              raw=link.crossing.raw)
            else:
                self._publishers[link.key] = self.node.create_publisher(
                    link.crossing.ros_cls, link.ros_name, LATCHED_QOS if entry.latched else STREAM_QOS,
                    event_callbacks=PublisherEventCallbacks(
                        matched=lambda info, key=link.key: self._matched(key, info.current_count)))
                self._heard[link.key] = self._publishers[link.key].get_subscription_count()
        for link in self.links:
            # a bridge process listens to every key from the start: it keeps the latched messages for a
            # late ROS node even after the runner is gone; hosted, a key once a ROS node takes its topic
            if link.key in self._publishers and (not self.hosted or self._heard[link.key]):
                self._listen(link)
        self.node.create_timer(GRAPH_POLL_S, self._watch_graph)
        log.info("%s: %d keys of %s bridged (Zenoh namespace '%s'%s); identity %s", node_name, len(self.links),
                 domain.name, bus_config.namespace, ", hosted on the runner's session" if self.hosted else "",
                 self.sender_id)

    # -- Zenoh -> ROS ----------------------------------------------------------------
    def _listen(self, link: Link) -> None:
        """Subscribe ``link``'s key on Zenoh, for good.  Hosted, only once a ROS node subscribes its
        topic: until then the bridge is no subscriber, so the runner, which publishes /clock and the
        labels only while they are heard (``Publisher.put_if_heard``), encodes and puts neither per
        step for a ROS node that takes neither.  A latched key's current message is asked of its
        publisher once subscribed (the runner's queryable), and handed on unless a newer one came first."""
        if link.key in self._listening:
            return
        self._listening[link.key] = 0

        def arrived(data: bytes, msg: Any = None) -> None:
            self._listening[link.key] += 1
            self._to_ros(link, data, msg)

        # hosted, the runner's message itself comes with its payload: no decoding of what it just encoded
        self.bus.subscribe_raw(link.key, arrived, direct=True,
                               on_decoded=(lambda msg, data: arrived(data, msg)) if self.hosted else None)
        if link.entry.latched:
            last = self.bus.get_latched(link.key, link.entry.message, timeout=0.5)
            with self._latched_lock:
                if last is not None and not self._listening[link.key]:
                    self._to_ros(link, encode(last))

    def _to_ros(self, link: Link, data: bytes, msg: Any = None) -> None:
        """Nothing is converted for a topic nobody subscribes in ROS (per step, /clock and the labels
        are the common case): a volatile message would reach nobody; a latched one is kept, and handed
        on when a subscriber comes (its match event, or the graph watch within GRAPH_POLL_S; transient
        local does the rest).  Who subscribes is the count the publisher's match events keep
        (``_heard``): asking rclpy per message cost as much as the CDR encoding."""
        if not link.entry.latched:
            if self._heard[link.key]:
                self._publish(link, data, msg)
            return
        with self._latched_lock:  # a message and the late hand-on keep their order
            if self._heard[link.key]:
                self._unheard.pop(link.key, None)
                self._publish(link, data, msg)
            else:
                self._unheard[link.key] = (link, data)

    def _matched(self, key: str, count: int) -> None:
        self._heard[key] = count
        if count:
            self._hand_on_unheard()

    def _hand_on_unheard(self) -> None:
        """Refresh the subscriber counts from rclpy (should a match event be missed) and hand each
        kept latched message on to a topic that has a subscriber now."""
        with self._latched_lock:
            for key, publisher in self._publishers.items():
                self._heard[key] = publisher.get_subscription_count()
        for link in self.links:
            if link.key in self._publishers and self._heard[link.key] and link.key not in self._listening:
                self._listen(link)
        with self._latched_lock:
            for key, (link, data) in list(self._unheard.items()):
                if self._heard[key]:
                    del self._unheard[key]
                    self._publish(link, data)

    def _publish(self, link: Link, data: bytes, decoded: Any = None) -> None:
        try:
            msg = link.crossing.to_ros(data, decoded)
        except Exception as exc:  # a bad payload from a Zenoh node: dropped here, never crashes the bridge
            self.counts["bad_from_zenoh"] += 1
            text = self._limiter.admit("bad_from_zenoh", f"dropped a bad message on {link.key}: {exc}")
            if text is not None:
                log.warning("%s", text)
            return
        self._publishers[link.key].publish(msg)
        self.counts["to_ros"] += 1

    def _serve_for_ros(self, link: Link) -> None:
        """A service the controller serves: Zenoh requests become ROS calls."""
        client = self.node.create_client(link.crossing.ros_cls, link.ros_name)

        def handle(request: Any) -> Any:
            if not client.wait_for_service(timeout_sec=2.0):
                raise BusError(f"no ROS server for {link.ros_name}")
            response = client.call(to_ros(request, link.crossing.ros_cls.Request), timeout_sec=2.0)
            if response is None:
                raise BusError(f"{link.ros_name}: no ROS answer within 2 s")
            return msgspec.convert(from_ros(response), link.entry.reply)

        self.bus.serve(link.key, link.entry.message, handle)

    # -- ROS -> Zenoh ------------------------------------------------------------------
    def _to_zenoh(self, link: Link, msg: Any) -> None:
        decoded = None
        try:
            # hosted, the runner's inline subscriber takes the decoded message as it is (put_decoded)
            payload, decoded = link.crossing.from_ros_decoded(msg) if self.hosted else (link.crossing.from_ros(msg), None)
        except CdrError as exc:
            # bytes no publisher of this type writes (a node publishing raw bytes): forwarded as they
            # are, which is no JSON, so the runner rejects and records them as any malformed message
            self.counts["bad_from_ros"] += 1
            text = self._limiter.admit("bad_from_ros", f"a message on {link.ros_name} does not decode as "
                                                       f"{link.crossing.ros_name} ({exc}): forwarded as it is")
            if text is not None:
                log.warning("%s", text)
            payload = bytes(msg)
        try:
            self._controller_publisher(link).put_decoded(decoded, payload)
            self.counts["to_zenoh"] += 1
        except Exception:  # the bridge outlives anything a ROS node sends
            log.exception("could not forward a message of %s", link.ros_name)

    def _call_runner(self, link: Link, request: Any, response: Any) -> Any:
        """A ROS client's request, forwarded as the controller's; the runner's answer is the response
        (no answer is the response's defaults, ``result``/``success`` false, and logged)."""
        self.counts["service_calls"] += 1
        try:
            reply = self._controller(link).call(link.key, from_ros(request), link.entry.reply)
            for name in link.entry.reply.__struct_fields__:
                setattr(response, name, getattr(reply, name))
        except Exception as exc:
            self.counts["service_failures"] += 1
            if hasattr(response, "message"):  # std_srvs/Trigger: success false, and why
                response.message = f"no answer from the runner: {exc}"
            text = self._limiter.admit("service_failure", f"{link.ros_name}: {exc}")
            if text is not None:  # a ROS client polling a runner that is not up yet must not flood the log
                log.warning("%s", text)
        return response

    # -- the controller's identity ---------------------------------------------------------
    def _controller(self, link: Link) -> Speaker:
        """The identity that speaks for the ROS controller on the bus, declared when it first speaks."""
        with self._lock:
            if self._controller_speaker is None:
                self._generation += 1
                who = self._ros_sender(link) or "ros_controller"
                suffix = f"_{self._generation}" if self._generation > 1 else ""
                self._controller_speaker = self.bus.speaker(f"{self.node_name}/{who}{suffix}")
                self._controller_pubs = {}
                self._absent_since = None
                log.info("ROS controller %s plays as %s", who, self._controller_speaker.sender_id)
                if not self.hosted:  # a runner elsewhere sees the new liveliness token before the first request
                    time.sleep(0.1)
            return self._controller_speaker

    def _controller_publisher(self, link: Link) -> Publisher:
        pub = self._controller_pubs.get(link.key)  # the common case, without the lock
        if pub is not None:
            return pub
        speaker = self._controller(link)
        with self._lock:
            pub = self._controller_pubs.get(link.key)
            if pub is None:
                pub = self._controller_pubs[link.key] = speaker.publisher(link.key)
            return pub

    def _ros_sender(self, link: Link, attempts: int = 40) -> str | None:
        """The ROS node behind a link: the publisher of a topic, the client of a service (DDS
        discovery may lag the first message, by over 0.5 s on a loaded machine: looks for up to
        2 s, once per controller identity)."""
        for _ in range(attempts):
            name = self._ros_sender_now(link)
            if name is not None:
                return name
            time.sleep(0.05)
        return None

    def _ros_sender_now(self, link: Link) -> str | None:
        try:
            if not link.entry.service:
                infos = self.node.get_publishers_info_by_topic(link.ros_name)
                return infos[0].node_name if infos else None
            for name, ns in self.node.get_node_names_and_namespaces():
                if name == self.node_name:
                    continue
                clients = self.node.get_client_names_and_types_by_node(name, ns)
                if any(service == link.ros_name for service, _ in clients):
                    return name
        except Exception:
            log.exception("could not read the ROS graph")
        return None

    def _controller_present(self) -> bool:
        for link in self.links:
            if CONTROLLER not in link.entry.senders:
                continue
            count = self.node.count_clients(link.ros_name) if link.entry.service else \
                self.node.count_publishers(link.ros_name)
            if count:
                return True
        return False

    def _watch_graph(self) -> None:
        """A ROS controller that left the graph takes its Zenoh identity with it; a latched topic's
        first subscriber gets the latest message."""
        self._hand_on_unheard()
        if self._controller_speaker is None:
            return
        if self._controller_present():
            self._absent_since = None
            return
        now = time.monotonic()
        if self._absent_since is None:
            self._absent_since = now
        elif now - self._absent_since >= LEFT_AFTER_S:
            log.warning("the ROS controller left the ROS graph: withdrawing its identity %s",
                        self.withdraw_controller())

    # -- lifetime -----------------------------------------------------------------------
    def spin(self, stop: Callable[[], bool] = lambda: False) -> None:
        self.executor.add_node(self.node)  # one executor for the bridge's life
        try:
            while rclpy.ok() and not stop():
                # spin_once in a loop, not spin(): this rclpy's EventsExecutor.spin() kept the GIL and
                # stalled every other thread (Zenoh's callbacks publish into rclpy from theirs)
                self.executor.spin_once(timeout_sec=0.1)
        except (KeyboardInterrupt, ExternalShutdownException):
            pass

    def withdraw_controller(self) -> str | None:
        """Undeclare the ROS controller's identity (the runner sees it leave); its id, or None."""
        with self._lock:
            speaker, self._controller_speaker = self._controller_speaker, None
            self._controller_pubs = {}
        if speaker is None:
            return None
        speaker.close()
        return speaker.sender_id

    def close(self) -> None:
        """Withdraw every identity of the bridge; close its session unless it is the runner's."""
        self.withdraw_controller()
        if self.identity is not None:
            self.identity.close()
        if not self.hosted:
            self.bus.close()
        self.executor.shutdown()
        self.node.destroy_node()
        log.info("bridge closed: %s", self.counts)
