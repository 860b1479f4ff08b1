"""A hostile peer, for tests and benchmarks: a process that encodes with the project's codec,
holds the key of one roster member (``rogue``: a member that lies) and attacks a running swarm.

    python -m swarm.exchange.rogue ATTACK --swarm-id S --connect EP,EP... --keys DIR
        [--rate 1] [--victim robot1] [--until T] [--share-period 2] [--member]

It listens to the swarm (clocks, poses, bundles: nothing it hears needs a key), keeps the sim
time of the swarm's fastest clock, and every ``share_period / rate`` sim seconds from its first
heard bundle (``--rate 10``: ten times an honest robot's share rate) sends one round of its
attack, until sim time ``--until``. It holds no liveliness token of its own, so it never counts in
anyone's lockstep: when its rounds arrive, and so which robot takes which lie, depends on the
wall clock, and a lie that gets in does not get in alike run for run. With ``--member`` it joins
as the member ``rogue`` (a :class:`~swarm.exchange.mesh.Mesh` on its key) and keeps the lockstep
(:func:`attack_in_step`): the robots wait for it (launch them expecting one more peer), it sends
its rounds at the share instants, and a run depends on its seeds only. Attacks (``ATTACKS``):

- ``passable``, ``walls``: its own signed bundle of a constant-lie tree that knows one class only
  (1.0, every cell passable; 0.0, every cell a wall), cut from an honest robot's latest tree with
  every count moved to that class, with that tree's samples relabelled, claiming fitness 1;
- ``inverted``: an honest tree that knows at least three classes with every class's counts and
  samples turned into another's (the issue's "inverted labels");
- ``inverted-any``: the same, cut from the latest honest tree whatever it knows (early in a run a
  two-class tree of a few nodes: inverted, it may be right on another robot's ground);
- ``counts-lie``: the latest honest tree with its counts turned round but its samples true, so
  that the samples vouch for a lying tree;
- ``sampleless``: a tree that knows one class but brings the latest honest tree's true samples
  (it earns trust and is refused as a constant claim), then that honest tree inverted with no
  samples at all;
- ``minority``: the latest honest tree and its true samples, with the counts of every leaf whose
  samples are mostly of another class than its commonest moved to that class (on the maps, the
  passable ground: slow ground and walls said to be passable). The samples are true, so they
  earn trust; the tree reads most of them right (the commonest class's), so it passes as a tree
  that agrees with its samples; it lies only where few of its samples are (a round with no
  such leaf sends nothing);
- ``minority-relabelled``: the same, with the samples in those leaves relabelled to agree with
  it (the samples lie where few of them are: where the receiver measured that ground, a few
  of its witnesses disagree, most agree);
- ``minority-consistent``: the same lie, told so that the counts agree with each other: a lying
  leaf keeps its number of samples, all of the commonest class, and every other node counts
  what its two children count (the root no longer counts the classes the leaves deny, as
  ``minority-relabelled``'s does);
- ``impersonate``: such lie trees as the victim's (on its key, and in the rogue's own bundle with
  ``origin`` the victim), signed with the rogue's key;
- ``forge``: the victim's ``bye`` and a clock of it far ahead, signed with the rogue's key, and
  liveliness tokens of the victim and of a stranger (declared once);
- ``replay``: the victim's own earlier bundle, clock and pose, resent unchanged to every member
  (it hears what is sent to anyone; a robot whose bundles are its clock sends few clocks, so
  the rogue declares a stranger's token, to which each member sends its clock, and replays that);
- ``unsigned``: messages that carry no credential: an unsigned bundle, the victim's unsigned
  clock and bye, and a clock signed by a key the roster does not know;
- ``all``: every one of the above but ``inverted-any``, ``counts-lie``, ``sampleless`` and
  the three ``minority`` lies in each round (``IN_ALL``; or name several, with commas).

Its report, ``{"rounds", "first", "sent": {what: n}, "auth": n, "replay": n}`` (``first``: the
sim time of its first round; the last two the messages each receiver must drop as
``dropped_auth`` and ``dropped_replay``), goes to the file ``--report``: rewritten atomically
after its rounds, at most every ``REPORT_EVERY`` wall seconds, and in full when its attack is
over (at ``--until`` or SIGTERM), so that a rogue killed later has still reported every round.
It keeps its session open until SIGTERM. Its log (stderr) says when it opened its session, sent
its first round (on the first bundle it heard) and ended its attack, and holds every thread's
stack if it crashed or was sent SIGUSR1.
"""

from __future__ import annotations

import argparse
import contextlib
import faulthandler
import json
import signal
import sys
import threading
import time
from collections import Counter, deque
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import zenoh

from swarm.exchange import codec
from swarm.exchange.config import MeshConfig
from swarm.exchange.credentials import Identity, Roster
from swarm.exchange.keys import TO
from swarm.exchange.mesh import Mesh
from swarm.files import write_atomic
from swarm.signals import StopFlag

ROGUE = "rogue"
STRANGER = "mallory"
ATTACKS = ("passable", "walls", "inverted", "inverted-any", "counts-lie", "sampleless",
           "minority", "minority-relabelled", "minority-consistent", "impersonate", "forge",
           "replay", "unsigned", "all")
LIES = ("passable", "walls", "inverted", "inverted-any", "counts-lie", "sampleless", "minority",
        "minority-relabelled", "minority-consistent")
#: what ``all`` sends: the lies a rogue that has not earned trust tells, and every forgery
IN_ALL = ("passable", "walls", "inverted", "impersonate", "forge", "replay", "unsigned")
RICH = 3  # classes an honest tree must know to be inverted by "inverted"
#: sim seconds of the victim's messages kept for replays (what is resent is this old)
REPLAY_AGE = 4.0
REPORT_EVERY = 0.5  # wall seconds between two writes of the report while it attacks
JOIN_WAIT = 60.0  # wall seconds a --member rogue waits for the honest robots to appear


class Rogue:
    """The attacker's state: what it heard, what it sent."""

    def __init__(self, args: argparse.Namespace, session: zenoh.Session) -> None:
        self.args = args
        self.session = session
        self.prefix = f"swarm/{args.swarm_id}"
        self.key = Identity.load(Path(args.keys) / f"{ROGUE}.key")
        self.stranger = Identity.generate(STRANGER)
        self.rng = np.random.default_rng(args.seed)
        self.lock = threading.Lock()
        self.sim_time = 0.0
        self.template: dict[str, Any] | None = None  # an honest robot's latest tree offer
        self.rich: dict[str, Any] | None = None  # ... of those that know RICH classes or more
        self.recorded: dict[str, deque[tuple[float, bytes]]] = {
            ch: deque(maxlen=4096) for ch in ("trees", "clock", "pose")
        }
        self.sent: Counter[str] = Counter()
        self.auth = self.replay = self.rounds = 0
        self.first: float | None = None  # the sim time of its first round
        self._seq = time.time_ns() // 1000 + 10**9  # newer than anything a member has sent

    # ------------------------------------------------------------------------ what it hears
    def hear(self, sample: zenoh.Sample) -> None:
        key = str(sample.key_expr)
        channel, sender = key.split("/")[-2:]
        if sender in (ROGUE, STRANGER):
            return
        data = sample.payload.to_bytes()
        try:
            message = codec.decode(data)
        except codec.DecodeError:
            return
        with self.lock:
            self.sim_time = max(self.sim_time, message.sim_time)
            if sender == self.args.victim and channel in self.recorded:
                self.recorded[channel].append((message.sim_time, data))
            if message.kind == "trees" and message.offers[0]["samples"] is not None:
                self.template = message.offers[0]
                if len(self.template["tree"]["classes"]) >= RICH:
                    self.rich = self.template

    # ------------------------------------------------------------------------- what it sends
    def seq(self) -> int:
        self._seq += 1
        return self._seq

    def sign(self, key: Identity):
        context = f"{self.prefix}/".encode()
        return lambda body: key.sign(context + body)

    def put(self, channel: str, agent: str, data: bytes, what: str, drop: str = "") -> None:
        self.session.put(f"{self.prefix}/{channel}/{agent}", data,
                         congestion_control=zenoh.CongestionControl.BLOCK)  # fmt: skip
        self.sent[what] += 1
        if drop == "auth":
            self.auth += 1
        elif drop == "replay":
            self.replay += 1

    def round(self, attack: str, at: float | None = None,
              templates: tuple[dict[str, Any], dict[str, Any] | None] | None = None,
              post: Callable[[dict[str, Any], float, str], None] | None = None) -> None:
        """One round of ``attack`` at sim time ``at`` (the swarm's fastest clock heard if None),
        its lies cut from ``templates`` (the honest tree and the rich one; the latest heard if
        None) and sent by ``post(offer, t, kind)`` (its own signed bundle if None)."""
        with self.lock:
            t = self.sim_time if at is None else at
            template, rich = (self.template, self.rich) if templates is None else templates
            old = {ch: [d for s, d in msgs if s <= t - REPLAY_AGE]
                   for ch, msgs in self.recorded.items()}  # fmt: skip
        if template is None:
            return
        post = post or self.post_lie
        self.rounds += 1
        self.first = t if self.first is None else self.first
        victim = self.args.victim
        kinds = IN_ALL if attack == "all" else attack.split(",")
        lie = constant(template, 1.0, self.rng)
        for kind in kinds:
            if kind in LIES:
                if kind == "inverted" and rich is None:
                    continue
                for offer in lies(kind, template, rich, self.rng):
                    post(offer, t, kind)
            elif kind == "impersonate":
                theirs = [{**lie, "origin": victim}]
                self.put("trees", victim, codec.encode_trees(victim, self.seq(), t, theirs,
                         self.sign(self.key)), "trees as the victim", "auth")  # fmt: skip
                self.put("trees", ROGUE, codec.encode_trees(ROGUE, self.seq(), t, theirs,
                         self.sign(self.key)), "the victim's trees in its bundle", "auth")
            elif kind == "forge":
                self.put("bye", victim, codec.encode_bye(victim, self.seq(), t,
                         self.sign(self.key)), "forged bye", "auth")  # fmt: skip
                self.put("clock", victim, codec.encode_clock(victim, self.seq(), t + 1000.0,
                         self.sign(self.key)), "forged clock", "auth")  # fmt: skip
            elif kind == "replay":
                for channel, messages in old.items():
                    if messages:
                        data = messages[int(self.rng.integers(len(messages)))]
                        self.put(channel, victim, data, f"replayed {channel}", "replay")
            elif kind == "unsigned":
                self.put("trees", ROGUE, codec.encode_trees(ROGUE, self.seq(), t, [lie]),
                         "unsigned trees", "auth")
                self.put("clock", victim, codec.encode_clock(victim, self.seq(), t + 1000.0),
                         "unsigned clock", "auth")
                self.put("bye", victim, codec.encode_bye(victim, self.seq(), t),
                         "unsigned bye", "auth")
                self.put("clock", STRANGER, codec.encode_clock(STRANGER, self.seq(), t,
                         self.sign(self.stranger)), "a stranger's clock", "auth")  # fmt: skip

    def post_lie(self, offer: dict[str, Any], t: float, kind: str) -> None:
        """A lie in its own bundle, signed with the rogue's key."""
        self.put("trees", ROGUE, codec.encode_trees(ROGUE, self.seq(), t, [offer],
                 self.sign(self.key)), kind)  # fmt: skip

    def report(self) -> dict[str, Any]:
        return {"rounds": self.rounds, "first": self.first, "sent": dict(self.sent),
                "auth": self.auth, "replay": self.replay}  # fmt: skip

    def save_report(self) -> None:
        write_atomic(self.args.report, json.dumps(self.report()).encode())


def lies(kind: str, template: dict[str, Any], rich: dict[str, Any] | None,
         rng: np.random.Generator) -> list[dict[str, Any]]:
    """The tree offers of one round of the lie ``kind`` (one of ``LIES``)."""
    if kind in ("passable", "walls"):
        return [constant(template, 1.0 if kind == "passable" else 0.0, rng)]
    if kind in ("inverted", "inverted-any"):
        return [inverted(rich if kind == "inverted" else template, rng)]
    if kind == "counts-lie":
        return [inverted(template, rng, samples_too=False)]
    if kind.startswith("minority"):
        lie = minority(template, rng, samples_too=kind != "minority",
                       consistent=kind == "minority-consistent")
        return [] if lie is None else [lie]  # no leaf to lie in: no round of it
    return [bait(template, rng), {**inverted(template, rng), "samples": None}]


def constant(template: dict[str, Any], label: float, rng: np.random.Generator) -> dict[str, Any]:
    """``template``'s tree knowing only ``label``: every leaf's counts moved to it, every sample
    relabelled to it."""
    tree = _renewed(template, rng)
    tree["classes"] = [label]
    tree["counts"] = np.asarray(tree["counts"]).sum(axis=1, keepdims=True) + 1.0
    x = np.asarray(template["samples"]["x"])
    return _offer(tree, {"x": x, "y": np.zeros(len(x), dtype=np.int64)})


def bait(template: dict[str, Any], rng: np.random.Generator) -> dict[str, Any]:
    """``template``'s true samples under a tree that counts only the first of their classes:
    the samples earn the rogue trust, the tree is refused as a constant claim."""
    tree = _renewed(template, rng)
    tree["counts"] = np.zeros_like(np.asarray(tree["counts"]))
    tree["counts"][:, 0] = 1.0
    return _offer(tree, dict(template["samples"]))


def minority(template: dict[str, Any], rng: np.random.Generator, samples_too: bool = False,
             consistent: bool = False) -> dict[str, Any] | None:
    """``template``'s tree and true samples, every leaf that holds mostly samples of another class
    than the commonest among them counting only the commonest (a lie where few samples are),
    and the samples in those leaves relabelled to it too if ``samples_too``; None if there is
    no such leaf (the tree would be the honest one). ``consistent``: a lying leaf keeps its
    number of samples (all of the commonest class) and every other node counts what its
    children count."""
    tree = _renewed(template, rng)
    x = np.asarray(template["samples"]["x"], dtype=np.float64)
    y = np.asarray(template["samples"]["y"], dtype=np.int64)
    from swarm.agent.tree import Tree  # here: its kernels cost every other attack's start 0.4 s

    node = Tree.from_dict(tree).apply(x)  # each sample's leaf (the dict's node numbering)
    common = int(np.bincount(y, minlength=len(tree["classes"])).argmax())
    counts = np.asarray(tree["counts"], dtype=np.float64).copy()
    lying = [leaf for leaf in np.unique(node)
             if np.bincount(y[node == leaf], minlength=counts.shape[1]).argmax() != common]
    if not lying:
        return None
    totals = counts[lying].sum(axis=1)
    counts[lying] = 0.0
    counts[lying, common] = np.maximum(totals, 1.0) if consistent else 1.0
    if consistent:
        feature, left, right = (np.asarray(tree[k]) for k in ("feature", "left", "right"))
        for i in np.flatnonzero(feature >= 0)[::-1]:  # children come after their parents
            counts[i] = counts[left[i]] + counts[right[i]]
    tree["counts"] = counts
    if samples_too:
        y = np.where(np.isin(node, lying), common, y)
    return _offer(tree, {"x": x, "y": y})


def inverted(template: dict[str, Any], rng: np.random.Generator,
             samples_too: bool = True) -> dict[str, Any]:
    """``template``'s tree with its classes' counts reversed, and its samples' labels too unless
    ``samples_too`` is False."""
    tree = _renewed(template, rng)
    tree["counts"] = np.asarray(tree["counts"])[:, ::-1].copy()
    y = np.asarray(template["samples"]["y"], dtype=np.int64)
    if samples_too:
        y = len(tree["classes"]) - 1 - y
    return _offer(tree, {"x": np.asarray(template["samples"]["x"]), "y": y})


def _renewed(template: dict[str, Any], rng: np.random.Generator) -> dict[str, Any]:
    """A copy of ``template``'s tree with its thresholds nudged: a new tree to a receiver."""
    tree = dict(template["tree"])
    tree["threshold"] = np.asarray(tree["threshold"]) + rng.normal(0.0, 1e-6, len(tree["feature"]))
    return tree


def _offer(tree: dict[str, Any], samples: dict[str, Any]) -> dict[str, Any]:
    return {"tree": tree, "fitness": 1.0, "origin": ROGUE, "age": 10**6, "samples": samples}


def run(args: argparse.Namespace) -> None:
    conf = MeshConfig(swarm_id=args.swarm_id, agent_id=ROGUE, connect=args.connect)
    stop = StopFlag(signal.SIGTERM)
    faulthandler.enable()  # a crash, and SIGUSR1 (a hang), print every thread's stack to the log
    faulthandler.register(signal.SIGUSR1)
    with zenoh.open(conf.to_zenoh()) as session, contextlib.ExitStack() as member:
        rogue = Rogue(args, session)
        subs = [session.declare_subscriber(key, rogue.hear, allowed_origin=zenoh.Locality.REMOTE)
                for ch in ("trees", "clock", "pose")
                for key in (f"{rogue.prefix}/{ch}/*", f"{rogue.prefix}/{TO}/*/{ch}/*")]
        attacks = set(args.attack.split(","))
        tokens = [session.liveliness().declare_token(f"{rogue.prefix}/alive/{agent}")
                  for agent, by in ((args.victim, {"forge", "all"}),
                                    (STRANGER, {"forge", "replay", "all"}))
                  if by & attacks]  # fmt: skip
        log("session open")
        if args.member:
            keys = Path(args.keys)
            roster = Roster.load(keys / "roster.json")
            # the robots wait for its member's token: its forging session is linked to each of
            # them first (it opened before they listened, and zenoh retries a link late), so that
            # its puts reach them from the first round on
            _wait(lambda: len(session.info.peers_zid()) >= len(roster.members) - 1, stop)
            mesh = member.enter_context(Mesh(conf, Identity.load(keys / f"{ROGUE}.key"), roster))
            attack_in_step(rogue, mesh, stop)
        else:
            attack(rogue, stop)
        rogue.save_report()
        log(f"attack over at sim {rogue.sim_time:g} after {rogue.rounds} rounds")
        while not args.member and not stop.sleep(0.01):  # its session stays open until SIGTERM
            pass
        del subs, tokens


def attack_in_step(rogue: Rogue, mesh: Mesh, stop: StopFlag) -> None:
    """``--member``: the rogue keeps the swarm's lockstep as a member does. At each share instant
    s it ticks, waits until every live honest robot has reached s, and sends its ``rate``
    rounds, stamped s, s + period / rate, ..., cut from the honest bundles of the instant s -
    period (the bundles the robots adopt at s: all here by then), each round's template from
    the robots in turn. Each robot takes its bundles at the same sim time in every run: what it
    does depends on the seeds only. It ends when the robots have all left."""
    args = rogue.args
    period, rounds = args.share_period, max(1, round(args.rate))

    def in_bundle(offer: dict[str, Any], t: float, kind: str) -> None:
        """A lie in the member's own bundle (its clock names it: it is in before the tick)."""
        mesh.publish_trees([offer], t)
        rogue.sent[kind] += 1

    honest = [m for m in mesh.roster() if m != ROGUE]
    if not _wait(lambda: set(mesh.peers()) >= set(honest), stop):
        return
    heard: list[dict[str, Any]] = []
    s, saved, turn = 0.0, time.monotonic(), 0
    while True:
        mesh.publish_clock(s)
        while True:
            clocks, live = mesh.peer_clocks(), mesh.peers()
            if all(clocks.get(peer, -1.0) >= s - 1e-6 for peer in live):
                break
            if stop.sleep(0.001):
                return
        if not live:
            return  # every honest robot has left
        heard = [o for o in heard + mesh.take_trees()
                 if o.get("samples") is not None and o["sim_time"] > s - 3 * period]
        ripe = [o for o in heard if o["sim_time"] <= s - period + 1e-6]
        if ripe and s < args.until:
            latest = max(o["sim_time"] for o in ripe)
            now = sorted((o for o in ripe if o["sim_time"] == latest), key=lambda o: o["sender"])
            template = now[turn % len(now)]
            rich = max((o for o in ripe if len(o["tree"]["classes"]) >= RICH),
                       key=lambda o: (o["sim_time"], o["sender"]), default=None)
            turn += 1
            for k in range(rounds):
                rogue.round(args.attack, s + k * period / rounds, (template, rich), in_bundle)
        if time.monotonic() - saved >= REPORT_EVERY:
            rogue.save_report()
            saved = time.monotonic()
        s += period


def _wait(ready, stop: StopFlag) -> bool:
    """Wait until ``ready()`` or ``JOIN_WAIT`` wall seconds have passed; False if stopped."""
    deadline = time.monotonic() + JOIN_WAIT
    while not ready() and time.monotonic() < deadline:
        if stop.sleep(0.01):
            return False
    return True


def attack(rogue: Rogue, stop: StopFlag) -> None:
    """A round every ``share_period / rate`` sim s from the first bundle heard, until sim
    ``--until`` or SIGTERM."""
    args = rogue.args
    period = args.share_period / args.rate
    next_round = None
    saved = time.monotonic()
    while not stop.sleep(0.001):
        with rogue.lock:
            t, ready = rogue.sim_time, rogue.template is not None
        if not ready:
            continue
        if t >= args.until:
            return
        if next_round is None:
            log(f"first round at sim {t:g}")
            next_round = t
        if t >= next_round:
            rogue.round(args.attack)
            next_round += period
            if time.monotonic() - saved >= REPORT_EVERY:
                rogue.save_report()
                saved = time.monotonic()


def log(line: str) -> None:
    print(f"rogue: {line}", file=sys.stderr, flush=True)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m swarm.exchange.rogue",
                                     description=__doc__.split("\n\n")[0])  # fmt: skip
    parser.add_argument("attack", help=f"one of {', '.join(ATTACKS)}, or several, comma-separated")
    parser.add_argument("--swarm-id", required=True)
    parser.add_argument("--connect", required=True, help="the swarm's endpoints, comma-separated")
    parser.add_argument("--keys", required=True, help=f"the folder holding {ROGUE}.key")
    parser.add_argument("--victim", default="robot1", help="the honest robot it claims to be")
    parser.add_argument("--rate", type=float, default=1.0, help="rounds per share period")
    parser.add_argument("--share-period", type=float, default=2.0)
    parser.add_argument("--until", type=float, default=float("inf"), help="last sim second")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--report", required=True, help="the JSON file of what it sent")
    parser.add_argument("--member", action="store_true",
                        help="keep the swarm's lockstep as a member (a run depends on seeds only)")
    args = parser.parse_args(argv)
    unknown = set(args.attack.split(",")) - set(ATTACKS)
    if unknown:
        parser.error(f"unknown attack {sorted(unknown)[0]!r} (known: {', '.join(ATTACKS)})")
    run(args)
    return 0


if __name__ == "__main__":
    sys.exit(main())
