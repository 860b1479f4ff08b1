"""The zenoh mesh: gossip of tree bundles, clocks and poses, membership, catch-up for late joiners.

Per agent ``A`` of swarm ``S`` (see :mod:`swarm.exchange.keys`):

- puts tree bundles on ``swarm/S/trees/A`` (or, where the agent names the receivers, on
  ``swarm/S/to/R/trees/A`` for each receiver ``R``), poses on ``swarm/S/pose/A``, clock ticks on
  ``swarm/S/clock/A`` (or ``swarm/S/to/R/clock/A``) and a goodbye on ``swarm/S/bye/A``;
  subscribes to ``swarm/S/<channel>/*`` and ``swarm/S/to/A/{trees,clock}/*``;
- holds the liveliness token ``swarm/S/alive/A`` and watches ``swarm/S/alive/*`` (with history)
  for membership: a peer joins once its token is there *and* a message signed by it has been
  verified (a token carries no signature: anyone can declare one under any id), and leaves when
  its token goes (killed processes included) or when it says a signed goodbye; when a token
  appears the mesh sends its own clock to the newcomer, so that it hears a signed message at
  once;
- names in each clock tick the sim time of its own latest tree bundle, and counts a peer's tick
  only once it holds the bundle that tick names: a peer's clock past a share instant then means
  its bundle of that instant is here, whatever overtook what on the way (a bundle the agent
  says was not sent here is not waited for); a bundle is a tick of its own sim time too (a
  sender need not tick at the instant it shares): one that is ahead of the clock counted moves
  it;
- answers queries on ``swarm/S/best/A`` with its last bundle, and queries ``swarm/S/best/*`` at
  start and ``swarm/S/best/P`` whenever a peer P joins, so that a late joiner catches up at once.

Every message is signed by its sender (:mod:`swarm.exchange.credentials`) over the swarm's context
``swarm/S/`` and its bytes. zenoh's callbacks check size, the signature against the roster's key
for the id the key names, and rate, and queue raw bytes (:class:`Inbox`); decoding, the replay
check (:class:`Freshness`) and all state changes happen in the caller's thread, whenever a public
method is called. Tree bundles wait
undecoded (at most ``tree_queue`` of them, drop-oldest) until :meth:`Mesh.take_trees` or
:meth:`Mesh.peer_clocks` (a bundle carries its sender's clock), so that polling ``peers()``
never pays for decoding trees. ``Mesh`` satisfies ``swarm.agent.gossip.Gossip``.

>>> from swarm.exchange.config import MeshConfig
>>> from swarm.exchange.credentials import generate
>>> roster, keys = generate(["solo"])
>>> with Mesh(MeshConfig(swarm_id="doc", agent_id="solo"), keys["solo"], roster) as mesh:
...     mesh.publish_clock(1.0)
...     sorted(mesh.peers()), mesh.take_trees(), mesh.peer_clocks()
([], [], {})
"""

from __future__ import annotations

import functools
import itertools
import logging
import math
import threading
import time
from collections import Counter, deque
from collections.abc import Callable, Container
from typing import Any

import zenoh

from swarm.exchange import codec
from swarm.exchange.codec import DecodeError
from swarm.exchange.config import LocalEndpoints, MeshConfig, local_endpoints
from swarm.exchange.credentials import Identity, Roster
from swarm.exchange.freshness import Freshness
from swarm.exchange.inbox import Inbox
from swarm.exchange.keys import ALIVE, BEST, CHANNELS, TREES, Keys

#: channels a message may also travel on to one member alone (``swarm/S/to/R/<channel>/A``)
ADDRESSED = (TREES, "clock")

__all__ = ["Mesh", "MeshConfig", "LocalEndpoints", "local_endpoints"]

log = logging.getLogger("swarm.exchange")

#: channel a message arrived on -> the message kind it must carry
_KIND_OF = {**{channel: channel for channel in CHANNELS}, BEST: "trees"}
MAX_EVENTS = 4096
#: where an agent's CPU time in the mesh goes: sending (encode, sign, put), receiving (decode,
#: check, apply) in its own thread, and zenoh's callbacks (size, signature, rate, queue)
BUSY = ("send", "receive", "callbacks")


def _timed(part: str):
    """Add the CPU time of each call of the method (its thread's: on a busy machine wall time
    would count the waits for a core too) to the mesh's ``_busy[part]``."""
    def wrap(method):
        @functools.wraps(method)
        def timed(self, *args, **kwargs):
            started = time.thread_time()
            try:
                return method(self, *args, **kwargs)
            finally:
                self._busy[part] += time.thread_time() - started
        return timed
    return wrap


class Mesh:
    """One agent's zenoh session, as the small interface the agent loop needs."""

    def __init__(self, config: MeshConfig, identity: Identity, roster: Roster) -> None:
        """``identity`` signs what this agent sends; ``roster`` names every member's key."""
        if identity.agent_id != config.agent_id:
            raise ValueError(f"the key is {identity.agent_id!r}'s, not {config.agent_id!r}'s")
        if roster.members.get(identity.agent_id) != identity.public_key:
            raise ValueError(f"the roster does not name this key for {identity.agent_id!r}")
        self.config = config
        self.agent_id = config.agent_id
        self.swarm_id = config.swarm_id
        self.keys = Keys(config.swarm_id, config.agent_id)
        self._identity, self._roster = identity, roster
        self._context = f"{self.keys.prefix}/".encode()  # signed with every message
        self._inbox = Inbox(
            config.queue_size,
            config.rate_limit,
            config.rate_burst,
            max_bytes=codec.MAX_MESSAGE_BYTES,
            max_queued_bytes=config.queue_bytes,
            authentic=self._authentic,
        )
        # increasing across restarts too, so that a receiver never mistakes them for replays
        self._seq = itertools.count(time.time_ns() // 1000)
        self._fresh = Freshness()
        self._sim_time = 0.0
        self._best: bytes | None = None
        self._lock = threading.Lock()  # guards membership, touched by zenoh's threads
        self._tokens: set[str] = set()  # liveliness tokens present (anyone can declare one)
        self._vouched: set[str] = set()  # signed a verified message since it last left
        self._members: set[str] = set()  # both: the peers
        self._announce: set[str] = set()  # newcomers (a token appeared) to send our clock to
        self._events: deque[tuple[str, str]] = deque(maxlen=MAX_EVENTS)
        self._to_query: list[str] = []
        self._clocks: dict[str, float] = {}
        self._held: dict[str, float] = {}  # per peer, the sim time of its latest bundle decoded
        self._unheld: dict[str, tuple[float, float]] = {}  # (clock, bundle it names) not held
        self._best_time: float | None = None  # the sim time of our latest bundle
        self._poses: dict[str, tuple[float, float, float, float]] = {}
        self._bundles: deque[tuple[str, str, bytes]] = deque()  # raw, decoded in take_trees
        self._offers: list[dict[str, Any]] = []
        self._known: Container[str] = frozenset()  # keys of trees the agent has judged
        self._sent_here: Callable[[str, float], bool] = lambda sender, sim_time: True
        self._to: dict[tuple[str, str], zenoh.Publisher] = {}  # per (receiver, channel)
        self._warned: set[tuple[str, str]] = set()
        self._closed = False
        self._busy = dict.fromkeys(BUSY, 0.0)

        self._session = zenoh.open(config.to_zenoh())
        try:
            self._declare()
        except BaseException:
            self._session.close()
            raise

    def _declare(self) -> None:
        session, keys = self._session, self.keys
        # trees and clock ticks must never be dropped under load (the default congestion control
        # drops): a lost bundle or tick changes what a peer learns, and so its run; poses may drop.
        # express: each message leaves at once instead of waiting to share a batch (latency first)
        self._publishers = {
            ch: session.declare_publisher(
                keys.own(ch),
                congestion_control=(
                    zenoh.CongestionControl.DROP if ch == "pose" else zenoh.CongestionControl.BLOCK
                ),
                express=True,
            )
            for ch in CHANNELS
        }
        self._subscribers = [
            session.declare_subscriber(
                keys.all_of(channel), self._on_sample, allowed_origin=zenoh.Locality.REMOTE
            )
            for channel in CHANNELS
        ]
        self._subscribers += [
            session.declare_subscriber(
                keys.inbox(channel), self._on_sample, allowed_origin=zenoh.Locality.REMOTE)
            for channel in ADDRESSED
        ]
        self._queryable = session.declare_queryable(keys.best, self._on_query, complete=True)
        liveliness = session.liveliness()
        self._alive_sub = liveliness.declare_subscriber(
            keys.all_of(ALIVE), self._on_alive, history=True
        )
        self._token = liveliness.declare_token(keys.alive)  # last: peers see us fully declared
        self._query(keys.all_of(BEST))

    # ------------------------------------------------------------------ zenoh threads: keep short

    @_timed("callbacks")
    def _on_sample(self, sample: zenoh.Sample) -> None:
        key = str(sample.key_expr)
        payload = sample.payload
        self._inbox.offer(Keys.channel_of(key), Keys.agent_of(key), payload.to_bytes, len(payload))

    @_timed("callbacks")
    def _on_reply(self, reply: zenoh.Reply) -> None:
        sample = reply.ok
        if sample is None:
            self._inbox.count("query_errors")
            return
        key = str(sample.key_expr)
        if Keys.agent_of(key) == self.agent_id:
            return
        payload = sample.payload
        self._inbox.offer(BEST, Keys.agent_of(key), payload.to_bytes, len(payload))

    @_timed("callbacks")
    def _on_query(self, query: zenoh.Query) -> None:
        try:
            best = self._best
            if best is not None:
                query.reply(self.keys.best, best)  # on our concrete key, never the wildcard
        finally:
            query.drop()

    def _authentic(self, sender: str, data: bytes) -> bool:
        """Whether ``data`` ends in ``sender``'s signature of the swarm's context and its bytes."""
        part = codec.signed_part(data)
        if part is not None and self._roster.verify(sender, part[1], self._context + part[0]):
            return True
        self._log(sender, "auth", "no valid signature of a member with this id")
        return False

    @_timed("callbacks")
    def _on_alive(self, sample: zenoh.Sample) -> None:
        agent = Keys.agent_of(str(sample.key_expr))
        if agent == self.agent_id:
            return
        if sample.kind == zenoh.SampleKind.PUT:
            with self._lock:
                self._tokens.add(agent)
                if agent in self._vouched:
                    self._join(agent)
                else:
                    self._announce.add(agent)  # our signed clock, so that it can count us
        else:
            with self._lock:
                self._tokens.discard(agent)
            self._leave(agent)

    def _join(self, agent: str) -> None:
        """``agent`` (token there, a verified message heard) is a member now. Holds the lock."""
        if agent not in self._members:
            self._members.add(agent)
            self._events.append(("joined", agent))
            self._to_query.append(agent)

    def _vouch(self, agent: str) -> None:
        """A verified, new message came from ``agent``: with its token there, it is a member."""
        with self._lock:
            self._vouched.add(agent)
            if agent in self._tokens:
                self._join(agent)

    def _leave(self, agent: str) -> None:
        with self._lock:
            self._vouched.discard(agent)  # back only with a new signed message
            if agent not in self._members:
                return
            self._members.discard(agent)
            self._events.append(("left", agent))
            self._clocks.pop(agent, None)
            self._poses.pop(agent, None)
            self._held.pop(agent, None)
            self._unheld.pop(agent, None)
        self._inbox.forget(agent)

    # ---------------------------------------------------------------------------- caller's thread

    def _query(self, selector: str) -> None:
        self._session.get(selector, self._on_reply, timeout=self.config.query_timeout)

    def _pump(self) -> None:
        """Ask new peers for their best bundle; apply queued clocks, poses and goodbyes at once
        and set tree bundles aside undecoded (decoding them is :meth:`take_trees`'s work)."""
        if self._closed:
            return
        with self._lock:
            joined, self._to_query = self._to_query, []
            announce, self._announce = self._announce, set()
        if announce:
            self.publish_clock(self._sim_time, to=sorted(announce))
        for agent in joined:
            self._query(self.keys.of(BEST, agent))
        for channel, sender, data in self._inbox.drain():
            if channel in (TREES, BEST):
                if len(self._bundles) >= self.config.tree_queue:
                    self._drop_oldest_of_busiest()
                self._bundles.append((channel, sender, data))
            else:
                self._receive(channel, sender, data)

    def _drop_oldest_of_busiest(self) -> None:
        """Make room in the bundle queue at the cost of the sender with the most bundles in it,
        so that one member's flood never pushes out the others' bundles."""
        queued = Counter(sender for _, sender, _ in self._bundles)
        busiest = max(queued, key=queued.__getitem__)
        oldest = next(i for i, item in enumerate(self._bundles) if item[1] == busiest)
        del self._bundles[oldest]
        self._inbox.count("dropped_queue_full")

    @_timed("receive")
    def _receive(self, channel: str, sender: str, data: bytes) -> None:
        """Decode, check against the key it came on and against replays, and apply one message
        (its signature was checked when it arrived)."""
        try:
            message = codec.decode(data, self._known)
        except DecodeError as exc:
            self._drop(sender, exc.reason, exc.text)
            return
        if sender == self.agent_id:  # zenoh never hands us our own: someone resent it
            self._drop(sender, "replay", f"a {message.kind} of our own came back")
            return
        if message.sender != sender or message.kind != _KIND_OF.get(channel):
            self._drop(sender, "mismatch", f"{message.kind} from {message.sender} on {channel}")
            return
        foreign = {o["origin"] for o in message.offers} - {sender}
        if foreign:  # only its grower's signature vouches for a tree (a relay forwards that)
            self._drop(sender, "auth", f"a bundle of {sender} claims trees of {sorted(foreign)}")
            return
        if not self._fresh.accept(sender, message.kind, message.seq):
            self._drop(sender, "replay", f"{message.kind} seq {message.seq} is not new")
            return
        self._apply(message)

    def _drop(self, sender: str, reason: str, text: str) -> None:
        self._inbox.count(f"dropped_{reason}")
        self._log(sender, reason, text)

    def _log(self, sender: str, reason: str, text: str) -> None:
        """A warning for the first drop of each reason from each sender, debug after."""
        level = logging.DEBUG if (sender, reason) in self._warned else logging.WARNING
        self._warned.add((sender, reason))
        log.log(
            level, "%s: dropped a message from %r (%s): %s", self.agent_id, sender, reason, text
        )

    def _apply(self, message: codec.Message) -> None:
        sender = message.sender
        if message.kind == "bye":
            self._leave(sender)
            self._inbox.count("decoded")
            return
        if message.kind == "trees":
            for offer in message.offers:
                offer["sim_time"] = message.sim_time
                offer["at"] = message.at
                self._offers.append(offer)
            self._hold(sender, message.sim_time)
        elif message.kind == "clock":
            self._tick(sender, message.sim_time, message.bundle)
        elif message.kind == "pose":
            self._poses[sender] = (message.sim_time, *message.pose)  # type: ignore[misc]
        self._vouch(sender)
        self._inbox.count("decoded")

    def _hold(self, sender: str, sim_time: float) -> None:
        """A bundle of ``sender`` at ``sim_time`` is decoded: a tick that waited for it counts,
        and the bundle is a tick of its own (one behind the clock counted, a catch-up reply say,
        moves nothing)."""
        self._held[sender] = max(sim_time, self._held.get(sender, sim_time))
        waiting = self._unheld.get(sender)
        if waiting is not None and waiting[1] <= self._held[sender]:
            self._unheld.pop(sender, None)
            self._clocks[sender] = waiting[0]
        if sim_time > self._clocks.get(sender, -math.inf):
            self._clocks[sender] = sim_time

    def _tick(self, sender: str, sim_time: float, bundle: float | None) -> None:
        """A clock tick counts once the bundle it names is held (or if that bundle was not sent
        here); until then the newest waits."""
        if (bundle is None or bundle <= self._held.get(sender, -math.inf)
                or not self._sent_here(sender, bundle)):
            self._unheld.pop(sender, None)
            self._clocks[sender] = sim_time
        else:
            self._unheld[sender] = (sim_time, bundle)

    def _decode_bundles(self) -> None:
        """Decode the bundles set aside (their offers wait in ``_offers`` for take_trees)."""
        bundles, self._bundles = self._bundles, deque()
        for channel, sender, data in bundles:
            self._receive(channel, sender, data)

    def _next_seq(self) -> int:
        return next(self._seq)

    def _sign(self, body: bytes) -> bytes:
        return self._identity.sign(self._context + body)

    def _send(self, channel: str, data: bytes, to: list[str] | None) -> None:
        """Put on our key of ``channel`` (None: to every peer) or to each member of ``to``
        alone (a publisher each, declared the first time)."""
        if self._closed:
            return
        if to is None:
            self._publishers[channel].put(data)
        for receiver in to or ():
            publisher = self._to.get((receiver, channel))
            if publisher is None:
                publisher = self._to[receiver, channel] = self._session.declare_publisher(
                    self.keys.to(receiver, channel),
                    congestion_control=zenoh.CongestionControl.BLOCK, express=True)
            publisher.put(data)

    # ------------------------------------------------------------------------------ the interface

    @property
    def session(self) -> zenoh.Session:
        """The zenoh session (for extra declarations; the mesh owns and closes it)."""
        return self._session

    def wait(self, timeout: float | None = None) -> bool:
        """Block until an inbound message is queued (True) or ``timeout`` seconds pass (False),
        so that a loop with nothing else to do need not poll."""
        return self._inbox.wait(timeout)

    @_timed("send")
    def publish_trees(self, offers: list[dict[str, Any]], sim_time: float,
                      at: tuple[float, float] | None = None, to: list[str] | None = None) -> None:
        """Send ``offers`` as one bundle, sent from ``at`` (x, y), to the members ``to`` (None:
        every peer) and keep it for late joiners' queries."""
        if not offers:
            return
        data = codec.encode_trees(self.agent_id, self._next_seq(), sim_time, offers, self._sign,
                                  at)
        self._best = data
        self._best_time = self._sim_time = sim_time
        self._send(TREES, data, to)

    def roster(self) -> list[str]:
        """Every member the roster names (this agent too), sorted."""
        return sorted(self._roster.members)

    def expect_bundles(self, sent_here: Callable[[str, float], bool]) -> None:
        """``sent_here(sender, sim_time)`` says whether ``sender``'s bundle of ``sim_time`` is
        sent to this agent: a clock that names one that is not counts without it."""
        self._sent_here = sent_here

    def take_trees(self) -> list[dict[str, Any]]:
        """Offers received since the last call, oldest first; each has ``sender``, ``sim_time``
        (the sender's sim time when it published the bundle), ``at`` (where it was, or None)
        and ``key`` (:func:`codec.tree_key`)."""
        self._pump()
        self._decode_bundles()
        offers, self._offers = self._offers, []
        return offers

    def skip_trees(self, keys: Container[str]) -> None:
        """Trees with these keys need not be decoded: a bundle of only such trees comes as
        offers whose "tree" and "samples" are None (``keys`` is read as it changes)."""
        self._known = keys

    @_timed("send")
    def publish_clock(self, sim_time: float, to: list[str] | None = None) -> None:
        """Tell the members ``to`` (None: every peer) that this agent's sim time is here."""
        self._sim_time = sim_time
        data = codec.encode_clock(
            self.agent_id, self._next_seq(), sim_time, self._sign, bundle=self._best_time
        )
        self._send("clock", data, to)

    def peer_clocks(self) -> dict[str, float]:
        """Last sim time heard from each live peer (a tick that names a bundle not yet here
        does not count yet; the bundles set aside are decoded, since each is a tick)."""
        self._pump()
        self._decode_bundles()
        with self._lock:
            return {p: t for p, t in self._clocks.items() if p in self._members}

    @_timed("send")
    def publish_pose(self, sim_time: float, x: float, y: float, yaw: float) -> None:
        self._sim_time = sim_time
        data = codec.encode_pose(self.agent_id, self._next_seq(), sim_time, x, y, yaw, self._sign)
        self._send("pose", data, None)

    def peer_poses(self) -> dict[str, tuple[float, float, float, float]]:
        """Last ``(sim_time, x, y, yaw)`` of each live peer."""
        self._pump()
        with self._lock:
            return {p: pose for p, pose in self._poses.items() if p in self._members}

    def peers(self) -> set[str]:
        """Ids of the peers alive now (not this agent)."""
        self._pump()
        with self._lock:
            return set(self._members)

    def take_events(self) -> list[tuple[str, str]]:
        """Membership events since the last call, oldest first: ``("joined"|"left", agent_id)``."""
        self._pump()
        with self._lock:
            events = list(self._events)
            self._events.clear()
        return events

    def counters(self) -> dict[str, int]:
        """Inbound counters: received, decoded, dropped_<reason> (auth: no member's valid
        signature; replay: not new), query_errors, pending (received and not yet decoded: received
        is always decoded + pending + the drops); and busy_<part>_us, the CPU
        microseconds spent in each of ``BUSY``."""
        self._pump()
        counts = {"received": 0, "decoded": 0}
        counts.update(self._inbox.counters())
        counts["pending"] = counts.pop("queued") + len(self._bundles)
        counts.update({f"busy_{part}_us": round(s * 1e6) for part, s in self._busy.items()})
        return counts

    def close(self) -> None:
        """Say goodbye (so peers drop us at once) and release the session. Idempotent."""
        if self._closed:
            return
        try:
            data = codec.encode_bye(self.agent_id, self._next_seq(), self._sim_time, self._sign)
            self._session.put(self.keys.bye, data, congestion_control=zenoh.CongestionControl.BLOCK)
        finally:
            self._closed = True
            self._session.close()

    def __enter__(self) -> Mesh:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
