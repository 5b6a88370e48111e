"""A node's connection to the bus: typed publish/subscribe, services, liveliness.

Every payload is the JSON of a msgspec Struct (Zenoh encoding application/json).
Trial data is sent reliably with congestion control BLOCK: DROP would lose
messages under load.  Latched topics (the reference latched the problem
instance, the state and the labels) keep their last message and answer a Zenoh
``get`` on their key, so late joiners can read them.
"""

from __future__ import annotations

import logging
import os
import socket
import threading
from collections.abc import Callable
from dataclasses import dataclass
from queue import SimpleQueue
from typing import Any, Generic, TypeVar

import zenoh

from . import codec
from .config import BusConfig, BusError
from .names import ros_to_key

T = TypeVar("T")
R = TypeVar("R")

log = logging.getLogger("fmrc.bus")

NODES_PREFIX = "fmrc/nodes"
InProcess = Callable[[Any, bytes, "str | None"], None]  # a message put in this process: (message, payload, sender)
MAX_SENDER_BYTES = 256  # a longer attachment is cut: it is an identity, not data
_JSON = zenoh.Encoding.APPLICATION_JSON


# Every open session, closed before the interpreter waits for its threads at exit: zenoh-python
# starts a non-daemon thread with each session, so a session left open (an exception, a Ctrl-C
# during start-up) would keep the process alive for ever.
_open_sessions: dict[int, Any] = {}


def close_at_exit(closable: Any) -> None:
    """Have ``closable.close()`` called at interpreter exit (unless ``forget_at_exit``), before
    threads are joined."""
    _open_sessions[id(closable)] = closable


def forget_at_exit(closable: Any) -> None:
    _open_sessions.pop(id(closable), None)


def _close_open_sessions() -> None:
    for closable in list(_open_sessions.values()):
        try:
            closable.close()
        except Exception:
            pass


# runs before threading joins non-daemon threads (atexit runs after: too late); private, so untyped
threading._register_atexit(_close_open_sessions)  # type: ignore[attr-defined]


@dataclass(frozen=True)
class BadMessage:
    """A payload that arrived but could not be decoded; kept for the record."""

    key: str
    payload: bytes
    reason: str
    sender: str | None = None  # the sender's identity from the sample's attachment, if it gave one


def identity(node_key: str) -> str:
    """``<node-key>/<pid>@<host>``: this process's identity on the bus (its liveliness token is
    NODES_PREFIX/<identity>)."""
    return f"{node_key}/{os.getpid()}@{_hostname()}"


def nodes_at(endpoint: str, config_file: str | None = None, timeout: float = 1.0) -> list[str] | None:
    """Who serves ``endpoint``: None when nothing accepts connections there, else the identities
    of the fmrc nodes alive behind it (empty when it is not an fmrc bus or it cannot be joined)."""
    from .config import tcp_host_port

    hp = tcp_host_port(endpoint)
    if hp is not None:
        try:
            socket.create_connection(hp, timeout=0.5).close()
        except OSError:
            return None
    try:
        with Bus(BusConfig(connect=[endpoint], mode="client", config_file=config_file), "fmrc_probe") as bus:
            return [n for n in bus.alive_nodes(timeout) if n != bus.sender_id]
    except BusError:
        return [] if hp is not None else None


def sender_of(attachment: zenoh.ZBytes | None) -> str | None:
    """The identity a message's sender attached to it (see ``Bus.sender_id``), or None."""
    if attachment is None:
        return None
    try:
        text = attachment.to_bytes()[:MAX_SENDER_BYTES].decode("utf-8")
    except UnicodeDecodeError:
        return None
    return text or None


class Publisher(Generic[T]):
    def __init__(self, bus: Bus, key: str, latched: bool, sender: str | None = None, express: bool = True):
        """``express``: each message leaves in a frame of its own, at once.  False suits a message
        that is put just before an express one to the same subscribers (a state's clock before the
        state): it rides in that one's frame, so the pair costs one write and one wake-up of each
        receiver, not two.  It is not held back for it: Zenoh's sender is told of it at once and
        takes it whenever it runs before the next one is added (batching waits, up to
        ``transport/link/tx/queue/batching/time_limit``, only while a link is backed up)."""
        self.key = key
        self._sender = (sender or bus.sender_id).encode()
        self._express = express
        self._pub = bus._session.declare_publisher(
            key,
            encoding=_JSON,
            congestion_control=zenoh.CongestionControl.BLOCK,
            reliability=zenoh.Reliability.RELIABLE,
            express=express,
        )
        self._last: bytes | None = None
        self._held: T | None = None  # the latest message, kept unencoded while nobody subscribes
        self._queryable = bus._session.declare_queryable(key, self._answer) if latched else None
        self._bus, self._sender_id = bus, sender or bus.sender_id
        self._remote: Any = None  # the publisher to other sessions only (put_decoded), declared when first used
        self._heard: list[bool] | None = None  # put_if_heard: whether a subscriber matches, from a listener
        self._heard_lock = threading.Lock()
        self._matching: Any = None

    def put(self, msg: T) -> None:
        data = codec.encode(msg)
        handlers = self._bus._inline_handlers(self.key)
        # null: a NaN or infinity, which a receiver's decode rejects; an in-process one must see the same
        if handlers and b"null" not in data:
            self._put_in_process(msg, data, handlers)
        else:
            self.put_bytes(data)

    def put_bytes(self, data: bytes) -> None:
        if self._queryable is not None:
            self._last, self._held = data, None
        self._pub.put(data, attachment=self._sender)

    def put_decoded(self, msg: T | None, data: bytes) -> None:
        """``put_bytes(data)`` of a ``data`` that decodes to ``msg`` (a relay that has both, the
        hosted ROS 2 bridge).  When this session's only subscribers of the key take decoded messages
        (``inline_local`` ones, direct raw ones with ``on_decoded``), each is handed ``msg`` itself, on
        this thread, and never the same message again through Zenoh: no decoding and no routing through Zenoh
        inside the process (what a relay hosted on a runner's session costs per message); the other
        sessions get ``data`` as ever.  Otherwise (or when ``msg`` is None, or no subscriber of this
        session takes decoded messages) ``put_bytes(data)``.  The caller vouches that ``data``
        decodes to ``msg`` and passes the limits (codec.decode); the object is shared, so neither
        the caller nor a subscriber may change it afterwards (fmrc's nodes only read messages)."""
        handlers = self._bus._inline_handlers(self.key) if msg is not None else None
        if handlers:
            self._put_in_process(msg, data, handlers)
        else:
            self.put_bytes(data)

    def _put_in_process(self, msg: Any, data: bytes, handlers: list[InProcess]) -> None:
        if self._queryable is not None:
            self._last, self._held = data, None
        if self._remote is None:
            self._remote = self._bus._session.declare_publisher(
                self.key, encoding=_JSON, congestion_control=zenoh.CongestionControl.BLOCK,
                reliability=zenoh.Reliability.RELIABLE, express=self._express,
                allowed_destination=zenoh.Locality.REMOTE)
        self._remote.put(data, attachment=self._sender)
        for handler in handlers:
            handler(msg, data, self._sender_id)

    def put_if_heard(self, msg: T) -> bool:
        """`put` when a subscriber matches the key, else only hold `msg` as the latched value,
        encoded if a query asks for it.  What is saved is the encoding and the put of a message
        nobody reads (per step, /clock and the labels).  A subscriber of this session matches at
        once (the session's own list); one elsewhere once Zenoh's matching listener has said so,
        which follows Zenoh's routing a moment later: to that subscriber, no different from its
        declaration arriving that moment later.  (Asking Zenoh's matching status at every call
        cost more than the put.)"""
        if self._heard is None:
            with self._heard_lock:  # one listener, whichever thread puts first
                if self._heard is None:
                    self._heard = self._watch_matching()
        if self._heard[0] or self._bus._reaches_here(self.key):
            self.put(msg)
            return True
        if self._queryable is not None:
            self._held = msg
        return False

    def _watch_matching(self) -> list[bool]:
        """[whether a subscriber matches], kept by a matching listener from now on."""
        heard, changes, lock = [False], [0], threading.Lock()

        def changed(status: Any) -> None:
            with lock:
                heard[0] = bool(status.matching)
                changes[0] += 1

        self._matching = self._pub.declare_matching_listener(lambda status: _guard(changed, status))
        now = bool(self._pub.matching_status.matching)  # type: ignore[attr-defined]  # see SubscriberWatch
        with lock:
            if not changes[0]:  # a change reported meanwhile is newer than this
                heard[0] = now
        return heard

    def _answer(self, query: zenoh.Query) -> None:
        held, last = self._held, self._last
        if held is not None:
            last = codec.encode(held)
        if last is not None:
            query.reply(self.key, last, encoding=_JSON)

    def close(self) -> None:
        if self._queryable is not None:
            self._queryable.undeclare()
        for entity in (self._remote, self._matching):
            if entity is not None:
                entity.undeclare()
        self._pub.undeclare()


class SubscriberWatch:
    """Whether any subscriber on the bus matches a key (Zenoh's matching status of a publisher that
    never sends).  Zenoh says *whether* one matches, not *who*: a subscriber of this very session
    counts, and so does one on a wildcard (``**``); liveliness (``Bus.watch_nodes``) says who exists."""

    def __init__(self, bus: Bus, key: str, on_change: Callable[[bool], None]):
        self.key = key
        self._pub = bus._session.declare_publisher(key)
        self._listener = self._pub.declare_matching_listener(lambda status: _guard(on_change, status.matching))

    @property
    def matching(self) -> bool:
        return bool(self._pub.matching_status.matching)  # type: ignore[attr-defined]  # zenoh 1.10's stub says bool; it is a MatchingStatus

    def close(self) -> None:
        for entity in (self._listener, self._pub):
            try:
                entity.undeclare()
            except Exception:  # the session may be closing already
                pass


class Ring(Generic[T]):
    """The newest message of a key (`Bus.ring`), taken by the caller: `wait` for the next one, or
    `newest` without waiting.  Zenoh keeps one sender's messages in order on a link, and its network
    thread leaves each in the ring before it reads the next, so a message that came before another
    (on another ring or subscription of this session) is in its ring once the later one is handled:
    a controller that takes the tracker's ring when it handles a pose sees the measurements that
    were published before that pose."""

    def __init__(self, decode: Callable[[zenoh.Sample], T | None], subscriber: Any) -> None:
        self._decode, self._subscriber = decode, subscriber

    def wait(self) -> T | None:
        """The next message, waiting for it (without the GIL); None for a bad one (reported);
        BusError once the subscription is gone (the bus closed)."""
        try:
            sample = self._subscriber.recv()
        except Exception as exc:
            raise BusError(f"the subscription ended: {exc}") from None
        return self._decode(sample)

    def newest(self) -> T | None:
        """The message waiting in the ring, taken, or None (none, a bad one, or the bus closed)."""
        try:
            sample = self._subscriber.try_recv()
        except Exception:
            return None
        return self._decode(sample) if sample is not None else None


class Bus:
    """One Zenoh session of one node, with names resolved in the node's namespace."""

    def __init__(self, config: BusConfig, node: str):
        self.config = config
        self.namespace = config.namespace
        self.node = ros_to_key(node, config.namespace)
        conf = config.to_zenoh()
        if conf.get_json("mode") in ('"peer"', "null") and conf.get_json("scouting/gossip/enabled") == "false":
            log.warning("%s: a peer without gossip hears only the peers it connects to itself (a Zenoh "
                        "router does not forward between peers); be a client, or keep gossip on", self.node)
        self._closed = False
        self._lock = threading.Lock()
        self._entities: list[Any] = []
        self._token = None
        # this session's subscriptions that a put of its own reaches: (key expression, for one that
        # takes decoded messages its handler of (message, payload, sender), else None) (Publisher.put_decoded)
        self._local_subscriptions: list[tuple[str, InProcess | None]] = []
        self._reach_cache: dict[str, list[InProcess | None]] = {}
        try:
            self._session = zenoh.open(conf)
        except BusError:
            raise
        except Exception as exc:
            from .config import refused_hint

            raise BusError(f"cannot join the bus ({_describe(config)}): {exc}{refused_hint(conf)}") from None
        close_at_exit(self)
        # who this node is on the bus: its liveliness token is NODES_PREFIX/<sender_id>, and every
        # message it sends carries <sender_id> as its Zenoh attachment, so that a receiver can tell
        # which node sent a message and notice when that node goes away (watch_nodes)
        self.sender_id = identity(self.node)
        self._token = self._session.liveliness().declare_token(f"{NODES_PREFIX}/{self.sender_id}")

    def _subscribed(self, key: str, inline: InProcess | None = None) -> None:
        with self._lock:
            self._local_subscriptions.append((key, inline))
            self._reach_cache = {}

    def _reached(self, key: str) -> list[InProcess | None]:
        """This session's subscriptions a put on ``key`` reaches: for each, its in-process handler or None."""
        cache = self._reach_cache
        if key not in cache:
            target = zenoh.KeyExpr(key)
            with self._lock:
                cache[key] = [inline for expr, inline in self._local_subscriptions
                              if zenoh.KeyExpr(expr).intersects(target)]
        return cache[key]

    def _reaches_here(self, key: str) -> bool:
        """Whether a put on ``key`` reaches a subscription of this session."""
        return bool(self._reached(key))

    def _inline_handlers(self, key: str) -> list[InProcess] | None:
        """The in-process handlers of ``key`` when they are all of this session's subscriptions
        a put on ``key`` reaches (none is fine), else None."""
        reached = self._reached(key)
        return None if None in reached else reached  # type: ignore[return-value]  # no None in it then

    # -- names -------------------------------------------------------------
    def key(self, name: str) -> str:
        return ros_to_key(name, self.namespace)

    # -- topics ------------------------------------------------------------
    def publisher(self, name: str, latched: bool = False, express: bool = True) -> Publisher:
        """See ``Publisher`` for ``express``."""
        pub: Publisher[Any] = Publisher(self, self.key(name), latched, express=express)
        self._keep(pub)
        return pub

    def subscribe(
        self,
        name: str,
        type_: type[T],
        on_message: Callable[..., None],
        on_error: Callable[[BadMessage], None] | None = None,
        with_sender: bool = False,
        arrival_clock: Callable[[], int] | None = None,
        inline_local: bool = False,
        on_network_thread: bool = False,
    ) -> None:
        """Call ``on_message`` with each decoded message; undecodable ones go to ``on_error``.

        With ``with_sender`` the call is ``on_message(msg, sender)``, ``sender`` being the
        identity the sender attached (``Bus.sender_id`` of an fmrc node) or None.  With
        ``arrival_clock`` it is ``on_message(msg, sender, arrival)`` (or ``(msg, arrival)``),
        ``arrival`` being ``arrival_clock()`` read on Zenoh's network thread when the sample came
        off the link, in the order of that link: a message sent before a request of the same
        sender arrived before it, however late this subscription's thread handles it.

        With ``inline_local`` a message this very session put (a relay hosted in the process, such
        as the ROS 2 bridge on a runner's session) is handled on the thread that put it, without
        the handoff to a thread of the subscription's; a remote one as without it.  The putting
        thread is then the caller of ``on_message``: it must be one that may wait for its locks.

        With ``on_network_thread`` (and ``arrival_clock``) each message is handled on Zenoh's network
        thread itself, in the order of its link, right after its stamp: no handoff to a thread of
        the subscription's, whose wake-up a lockstep runner pays at every state.  Only for handlers
        that never wait long: a network thread held for longer than the lease (1 s) loses its links.
        A lockstep runner's step qualifies: its one wait, a publish blocked by a full queue, gives up
        after a quarter of a second (``config.BLOCK_WAIT_US``); a flood of messages then waits in
        the sender's link, not in a queue of ours."""
        handler = self._handler(name, type_, on_message, on_error, with_sender)
        if on_network_thread:
            if arrival_clock is None:
                raise ValueError("on_network_thread needs an arrival_clock")
            stamped = arrival_clock

            def inline(sample: zenoh.Sample) -> None:
                handler(sample, stamped())

            self._subscribed(self.key(name))
            self._keep(self._session.declare_subscriber(self.key(name), zenoh.handlers.Callback(inline, indirect=False)))
            return
        if arrival_clock is None:
            if not inline_local:
                self._subscribed(self.key(name))
                self._keep(self._session.declare_subscriber(self.key(name), handler))
                return

            def decoded(msg: Any, data: bytes, sender: str | None) -> None:  # a put_decoded of this session
                if with_sender:
                    _guard(on_message, msg, sender)
                else:
                    _guard(on_message, msg)

            self._subscribed(self.key(name), decoded)
            self._keep(self._session.declare_subscriber(self.key(name), zenoh.handlers.Callback(handler, indirect=False),
                                                        allowed_origin=zenoh.Locality.SESSION_LOCAL))
            self._keep(self._session.declare_subscriber(self.key(name), handler, allowed_origin=zenoh.Locality.REMOTE))
            return
        self._subscribed(self.key(name))
        queue: SimpleQueue[tuple[zenoh.Sample, int]] = SimpleQueue()

        def drain() -> None:
            while True:
                sample, arrival = queue.get()
                handler(sample, arrival)

        threading.Thread(target=drain, name=f"arrival:{name}", daemon=True).start()
        clock = arrival_clock

        def arrived(sample: zenoh.Sample) -> None:  # on the network thread: stamp and queue, nothing else
            queue.put((sample, clock()))

        self._keep(self._session.declare_subscriber(self.key(name), zenoh.handlers.Callback(arrived, indirect=False)))

    def ring(self, name: str, type_: type[T], on_error: Callable[[BadMessage], None] | None = None) -> Ring[T]:
        """The newest message on ``name``, kept for whoever takes it (`Ring`): Zenoh's network thread
        leaves each sample in a ring of one without the GIL, replacing the one not yet taken."""
        subscriber = self._session.declare_subscriber(self.key(name), zenoh.handlers.RingChannel(1))
        self._subscribed(self.key(name))
        self._keep(subscriber)
        return Ring(lambda sample: self._decode(name, type_, sample, on_error), subscriber)

    def subscribe_newest(self, name: str, type_: type[T], on_message: Callable[[T], None],
                         on_error: Callable[[BadMessage], None] | None = None, thread_name: str = "") -> None:
        """Call ``on_message`` with the newest message on ``name``, on a thread of this
        subscription's: a message that arrives while ``on_message`` runs replaces the one waiting
        (none if it was taken), so a slow consumer (a controller's policy) acts on the newest state,
        never on a backlog of stale ones.  One handoff, from Zenoh's ring (`ring`) to this thread,
        where a callback that handed the message to a policy's own thread made two (the latency of
        every state's round trip)."""
        ring = self.ring(name, type_, on_error)

        def take() -> None:
            while True:
                try:
                    msg = ring.wait()
                except BusError:  # undeclared: the bus is closing
                    return
                if msg is not None:
                    _guard(on_message, msg)

        threading.Thread(target=take, name=thread_name or f"newest:{name}", daemon=True).start()

    def subscribe_in_order(self, subscriptions: list[tuple]) -> None:
        """Subscribe to several keys, ``(name, type, on_message[, on_error])`` each, whose messages
        are handled one at a time on one thread of this call's, in the order they arrived.

        Zenoh keeps one sender's messages in order on a link, but its Python binding runs each
        subscriber's callback on a thread of its own, which loses that order across keys: a trial's
        end could be handled before its last state, or its first state before its instance.  Here
        the network thread only queues each sample (no decoding, no lock of ours), but that is Python
        on Zenoh's network thread: it needs the GIL, and a process that holds the GIL for longer than
        the lease (1 s) in one C call stalls the link, which is then dropped.  For the organiser's
        nodes, whose work per message is short; a controller (whose policy may hold the GIL for
        seconds) tells trials apart by stamp instead (the SDKs do)."""
        queue: SimpleQueue[tuple[Callable[[zenoh.Sample], None], zenoh.Sample]] = SimpleQueue()

        def drain() -> None:
            while True:
                handler, sample = queue.get()
                handler(sample)

        threading.Thread(target=drain, name=f"in-order:{subscriptions[0][0]}", daemon=True).start()
        def enqueue(handler: Callable[[zenoh.Sample], None]) -> Callable[[zenoh.Sample], None]:
            return lambda sample: queue.put((handler, sample))

        for name, type_, on_message, *on_error in subscriptions:
            handler = self._handler(name, type_, on_message, on_error[0] if on_error else None, False)
            self._subscribed(self.key(name))
            self._keep(self._session.declare_subscriber(
                self.key(name), zenoh.handlers.Callback(enqueue(handler), indirect=False)))

    def _handler(self, name: str, type_: type[T], on_message: Callable[..., None],
                 on_error: Callable[[BadMessage], None] | None, with_sender: bool) -> Callable[..., None]:
        """Decode a sample of key ``name`` and hand it on (see ``subscribe``)."""
        def callback(sample: zenoh.Sample, *extra: Any) -> None:
            msg = self._decode(name, type_, sample, on_error)
            if msg is None:
                return
            if with_sender:
                _guard(on_message, msg, sender_of(sample.attachment), *extra)
            else:
                _guard(on_message, msg, *extra)

        return callback

    def _decode(self, name: str, type_: type[T], sample: zenoh.Sample,
                on_error: Callable[[BadMessage], None] | None) -> T | None:
        """The message of a sample of key ``name``; None for a bad one, which goes to ``on_error``
        (or the log)."""
        data = b""  # an oversized payload is not even copied: its size is the reason
        try:
            codec.check_size(len(sample.payload))
            data = sample.payload.to_bytes()
            return codec.decode(data, type_)
        except codec.DecodeError as exc:
            bad = BadMessage(str(sample.key_expr), data, str(exc), sender_of(sample.attachment))
            if on_error is not None:
                _guard(on_error, bad)
            else:
                log.warning("%s: dropped bad message on %s: %s", self.node, self.key(name), exc)
            return None

    def subscribe_raw(self, name: str, on_bytes: Callable[[bytes], None], direct: bool = False,
                      on_decoded: Callable[[Any, bytes], None] | None = None) -> None:
        """Subscribe without decoding (tools that print or relay payloads).  ``direct``: ``on_bytes``
        runs on the thread that delivers the sample, no handoff to a thread of the subscriber's:
        the putting thread for a put of this session, Zenoh's network thread for another's; it must
        be quick and never wait (a relay that hands the payload on).  ``on_decoded`` (direct only):
        a put of this session whose message is at hand comes as ``on_decoded(message, payload)``
        instead, still on the putting thread (Publisher.put_decoded)."""
        def callback(sample: zenoh.Sample) -> None:
            _guard(on_bytes, sample.payload.to_bytes())

        handler = zenoh.handlers.Callback(callback, indirect=False) if direct else callback
        if direct and on_decoded is not None:
            decoded = on_decoded
            self._subscribed(self.key(name), lambda msg, data, sender: _guard(decoded, msg, data))
        else:
            self._subscribed(self.key(name))
        self._keep(self._session.declare_subscriber(self.key(name), handler))

    def get_latched(self, name: str, type_: type[T], timeout: float = 2.0) -> T | None:
        """The last message of a latched topic, or None if nobody holds one."""
        for reply in self._session.get(self.key(name), timeout=timeout):
            if reply.ok is not None:
                try:
                    return codec.decode(reply.ok.payload.to_bytes(), type_)
                except codec.DecodeError as exc:
                    log.warning("%s: bad latched message on %s: %s", self.node, name, exc)
        return None

    # -- services ----------------------------------------------------------
    def serve(
        self,
        name: str,
        request_type: type[T],
        handler: Callable[..., Any],
        on_error: Callable[[BadMessage], None] | None = None,
        with_sender: bool = False,
    ) -> None:
        """A service: each query's payload is a request; the handler's Struct is the reply.

        With ``with_sender`` the handler is called as ``handler(request, sender)``."""
        key = self.key(name)

        def callback(query: zenoh.Query) -> None:
            sender = sender_of(query.attachment)
            data = b""
            try:
                if query.payload is not None:  # requests are bounded like messages (codec's limits)
                    codec.check_size(len(query.payload))
                    data = query.payload.to_bytes()
                request = codec.decode(data, request_type)
            except codec.DecodeError as exc:
                if on_error is not None:
                    _guard(on_error, BadMessage(key, data, str(exc), sender))
                query.reply_err(codec.encode({"error": str(exc)}), encoding=_JSON)
                return
            try:
                reply = handler(request, sender) if with_sender else handler(request)
            except Exception as exc:  # a handler bug must not kill the queryable
                log.exception("%s: service %s failed", self.node, key)
                query.reply_err(codec.encode({"error": f"service failed: {exc}"}), encoding=_JSON)
                return
            query.reply(key, codec.encode(reply), encoding=_JSON)

        self._keep(self._session.declare_queryable(key, callback))

    def call(self, name: str, request: Any, reply_type: type[R], timeout: float = 2.0,
             sender: str | None = None) -> R:
        """Call a service; raise BusError when nobody answers or the answer is an error."""
        key = self.key(name)
        errors = []
        for reply in self._session.get(key, payload=codec.encode(request), timeout=timeout,
                                       attachment=(sender or self.sender_id).encode()):
            if reply.ok is not None:
                return codec.decode(reply.ok.payload.to_bytes(), reply_type)
            if reply.err is not None:
                errors.append(reply.err.payload.to_bytes().decode("utf-8", "replace"))
        if errors:
            raise BusError(f"service {key} refused the request: {'; '.join(errors)}")
        raise BusError(f"no answer from service {key} within {timeout} s")

    # -- liveliness --------------------------------------------------------
    def alive_nodes(self, timeout: float = 1.0) -> list[str]:
        """Liveliness tokens of every node on the bus: ``name/pid@host``."""
        found = []
        for reply in self._session.liveliness().get(f"{NODES_PREFIX}/**", timeout=timeout):
            if reply.ok is not None:
                found.append(str(reply.ok.key_expr)[len(NODES_PREFIX) + 1:])
        return sorted(set(found))  # a token can be reported by more than one route

    def watch_nodes(self, on_change: Callable[[str, bool], None]) -> None:
        """Call ``on_change(sender_id, alive)`` for every node on the bus now (alive=True) and
        whenever one appears or goes away: a closed session, a dead process or a lost link
        (Zenoh notices the latter within its lease, about 10 s by default; a process's exit
        closes its link at once)."""

        def callback(sample: zenoh.Sample) -> None:
            node = str(sample.key_expr)[len(NODES_PREFIX) + 1:]
            _guard(on_change, node, sample.kind == zenoh.SampleKind.PUT)

        self._keep(self._session.liveliness().declare_subscriber(f"{NODES_PREFIX}/**", callback, history=True))

    def watch_subscribers(self, name: str, on_change: Callable[[bool], None]) -> SubscriberWatch:
        """Call ``on_change(True)`` when some subscriber comes to match ``name`` and
        ``on_change(False)`` when none does any more (see SubscriberWatch); ``close()`` it to stop."""
        watch = SubscriberWatch(self, self.key(name), on_change)
        self._keep(watch)
        return watch

    def is_alive(self, node: str, timeout: float = 1.0) -> bool:
        prefix = ros_to_key(node, self.namespace) + "/"
        return any(n.startswith(prefix) for n in self.alive_nodes(timeout))

    @property
    def closed(self) -> bool:
        return self._closed

    def speaker(self, node: str) -> Speaker:
        """A second identity on this session (see Speaker); ``close()`` it to withdraw it."""
        speaker = Speaker(self, node)
        self._keep(speaker)
        return speaker

    # -- lifetime ----------------------------------------------------------
    def _keep(self, entity: Any) -> None:
        with self._lock:
            self._entities.append(entity)

    def close(self) -> None:
        """Undeclare everything and close the session (an unclosed session can hang exit)."""
        with self._lock:
            if self._closed:
                return
            self._closed = True
            entities, self._entities = self._entities, []
        for entity in reversed(entities):
            try:
                (entity.close if isinstance(entity, (Publisher, SubscriberWatch, Speaker)) else entity.undeclare)()
            except Exception:
                pass
        try:
            if self._token is not None:
                self._token.undeclare()
        except Exception:
            pass
        try:
            self._session.close()
        except zenoh.ZError as exc:  # e.g. a link to a frozen peer that cannot flush: closing must not fail
            log.warning("%s: Zenoh's session close did not complete (%s); going on", self.node, exc)
        forget_at_exit(self)

    def __enter__(self) -> Bus:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


class Speaker:
    """Another node's identity on a session of this process: its own liveliness token and sender
    attachment, no session of its own.  The ROS 2 bridge speaks for a ROS controller this way, on
    its own session or on the runner's when it is hosted there (a session delivers its own puts
    and queries to its own subscribers and queryables in the process, with no network hop).  The
    token goes when the speaker is closed, or with the session."""

    def __init__(self, bus: Bus, node: str):
        self.bus = bus
        self.sender_id = identity(ros_to_key(node, bus.namespace))
        self._lock = threading.Lock()
        self._publishers: list[Publisher] = []
        self._token: Any = bus._session.liveliness().declare_token(f"{NODES_PREFIX}/{self.sender_id}")

    def publisher(self, name: str, latched: bool = False) -> Publisher:
        pub: Publisher[Any] = Publisher(self.bus, self.bus.key(name), latched, sender=self.sender_id)
        with self._lock:
            self._publishers.append(pub)
        return pub

    def call(self, name: str, request: Any, reply_type: type[R], timeout: float = 2.0) -> R:
        return self.bus.call(name, request, reply_type, timeout, sender=self.sender_id)

    def close(self) -> None:
        with self._lock:
            token, self._token = self._token, None
            publishers, self._publishers = self._publishers, []
        for entity in (*publishers, token):
            try:
                if entity is not None:
                    (entity.close if isinstance(entity, Publisher) else entity.undeclare)()
            except Exception:  # the session may be closing already
                pass


def _guard(fn: Callable[..., None], *args: Any) -> None:
    # an exception escaping a Zenoh callback is printed by Zenoh and lost; log it instead
    try:
        fn(*args)
    except Exception:
        log.exception("callback %s failed", getattr(fn, "__qualname__", fn))


def _hostname() -> str:
    return socket.gethostname().replace("/", "_").replace("*", "_") or "host"


def _describe(config: BusConfig) -> str:
    parts = [f"mode {config.resolved_mode()}"]
    if config.listen:
        parts.append("listen " + ",".join(config.listen))
    if config.connect:
        parts.append("connect " + ",".join(config.connect))
    if config.config_file:
        parts.append("config " + config.config_file)
    return "; ".join(parts)
