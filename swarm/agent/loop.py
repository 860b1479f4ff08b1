"""The robot's loop: step the world, label what it crossed, learn, replan, drive, share.

One :class:`Agent` is one robot. Its world, network and telemetry are handed in, so the loop
imports no transport: ``gossip`` is anything with the :class:`~swarm.agent.gossip.Gossip` methods
(``None`` for a robot alone). Everything runs on sim time; peers are kept in step by the lag bound
and by a barrier at every share instant, so that results depend on seeds, not machine speed.
"""

from __future__ import annotations

import hashlib
import json
import math
import signal
import time as wallclock
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from swarm.agent import checkpoint, truth
from swarm.agent.adoption import AdoptionQuota
from swarm.agent.controller import PathFollower, StuckDetector
from swarm.agent.forest import EvolutionaryForest
from swarm.agent.gossip import Gossip
from swarm.agent.planner import NoPath, cell_costs, path_cost, plan, with_clearance
from swarm.agent.telemetry import NullRecorder
from swarm.agent.tree import Tree, TreeFormatError
from swarm.config import AgentConfig
from swarm.world.labels import Labeler
from swarm.world.terrain import KP_CLASSES

ESCAPES = (((-0.5, -0.5), 5.0), ((-0.6, 0.6), 2.0), ((0.6, -0.6), 2.0))
"""Escape manoeuvres (wheel speeds as shares of cruise speed, sim seconds at most): back off (it
ends early once RECOVERY_DISTANCE away), then spin left, then spin right."""
MAX_STUCK_LOG = 50          # stuck events whose (t, x, y, yaw) the record keeps
RECOVERY_DISTANCE = 0.3     # ... or until this far (m) from where it got stuck
OFF_PATH = 1.5              # metres off the planned path that force a replan
REPLAN_CHANGE = 0.002       # share of cells whose believed cost changed by half that forces one
SWITCH_GAIN = 0.2           # a changed belief swaps the path only for one this much cheaper
FOREST_LOG_PERIOD = 1.0     # sim seconds between forest statistics logged to rerun
SURPRISE_PERIOD = 0.5       # sim seconds between belief refreshes forced by surprising samples
CLOCK_PERIOD = 0.1          # sim seconds between clock ticks sent to peers
PROGRESS_PERIOD = 10.0      # sim seconds between progress lines
STARTUP_WAIT = 60.0         # wall seconds to wait for the expected peers to appear
RETICK_WALL = 0.05          # wall seconds between repeats of its clock while it waits for peers
PEER_WAIT = 120.0           # wall seconds a live but silent peer may hold this one back


@dataclass
class Record:
    """What one run of one robot did: written as JSON to the run's folder."""

    robot: int
    mode: str
    map: str
    seed: int
    goals: int
    goal_times: list[float] = field(default_factory=list)
    finished: bool = False
    sim_time: float = 0.0
    distance: float = 0.0
    samples: int = 0
    stuck: int = 0
    stuck_at: list[tuple[float, float, float, float]] = field(default_factory=list)
    bumps: int = 0
    replans: int = 0
    trees_sent: int = 0
    trees_received: int = 0
    trees_adopted: int = 0
    trees_culled: int = 0
    trees_rejected: int = 0
    adoptions: list[tuple[float, float]] = field(default_factory=list)  # (sim t, unix time)
    max_lag: float = 0.0
    peers: dict[str, dict[str, Any]] = field(default_factory=dict)  # per peer: see Agent._peer
    peer_waits: int = 0
    accuracy: list[tuple[float, float]] = field(default_factory=list)
    network: dict[str, int] = field(default_factory=dict)
    wall_time: float = 0.0
    status: str = "running"


class Agent:
    """One robot: ``run()`` drives it through its goals and returns its :class:`Record`."""

    def __init__(
        self,
        cfg: AgentConfig,
        world: Any,
        gossip: Gossip | None = None,
        recorder: Any = None,
        out_dir: str | Path | None = None,
        resume: bool = False,
        expect_peers: int = 0,
        progress: Callable[[dict[str, Any]], None] | None = None,
    ) -> None:
        self.cfg = cfg
        self.world = world
        self.map = world.map
        self.gossip = gossip if cfg.mode == "exchange" else None
        self.telemetry = recorder or NullRecorder()
        self.recording = recorder is not None
        self.out_dir = Path(out_dir) if out_dir else None
        self.expect_peers = expect_peers
        self.progress = progress or (lambda line: None)
        self.id = gossip.agent_id if gossip is not None else f"robot{cfg.robot}"
        self.learns = cfg.mode in ("solo", "exchange")
        self.forest = EvolutionaryForest(seed=robot_seeds(cfg.seed, cfg.robot)[1],
                                         **cfg.forest_params())
        if resume:
            self._resume()
        self.goals = [tuple(g) for g in self.map.goals[cfg.robot]]
        self.record = Record(robot=cfg.robot, mode=cfg.mode, map=self.map.name, seed=cfg.seed,
                             goals=len(self.goals))
        rows, cols = self.map.shape
        self._cells = np.stack(np.meshgrid(np.arange(rows), np.arange(cols), indexing="ij"),
                               axis=-1).reshape(-1, 2)
        self._kp = np.asarray(KP_CLASSES, dtype=float)
        self._blocked = np.zeros(self.map.shape, dtype=bool)
        self._measured = np.full(self.map.shape, np.nan)      # the class this robot measured
        self._believed = np.ones(self.map.shape)
        self._knowledge: tuple[int, ...] = ()      # what the belief was last computed from
        self._next_forest_log = 0.0
        self._escapes = 0                           # stuck again and again at one spot
        self._follower = PathFollower(wheel_base=world.wheel_base,
                                      max_wheel_speed=cfg.cruise_speed)
        self._stuck = StuckDetector()
        self._labeler = Labeler()
        self._costs = np.ones(self.map.shape)
        self._path: list[tuple[int, int]] = []      # the cells of the path being followed
        self._seen_trees: set[str] = set()
        self._quota = AdoptionQuota(per_share=cfg.share_trees)
        self._pending: list[dict[str, Any]] = []
        self._members: set[str] = set()
        self._stop = False

    # -- the loop ---------------------------------------------------------------------------

    def run(self) -> Record:
        started = wallclock.monotonic()
        previous = signal.signal(signal.SIGTERM, self._on_sigterm)
        try:
            self._run()
        finally:
            signal.signal(signal.SIGTERM, previous)
            self.record.wall_time = wallclock.monotonic() - started
            self._save()
            self.telemetry.close()
        return self.record

    def _run(self) -> None:
        cfg = self.cfg
        obs = self.world.reset()
        self._telemetry_terrain()
        self._wait_for_peers_to_join()
        goal = 0
        command = (0.0, 0.0)
        recover_until, backed_from, recovery = -1.0, (obs.x, obs.y), (0.0, 0.0)
        next_replan = next_share = next_clock = next_ckpt = next_log = next_progress = 0.0
        next_surprise = 0.0
        last_xy = (obs.x, obs.y)
        self._refresh_belief(obs.time)
        self._replan(obs, goal, force=True)
        paced_from = wallclock.monotonic()
        while goal < len(self.goals) and obs.time < cfg.time_limit and not self._stop:
            if self.gossip is not None and obs.time >= next_clock:
                self.gossip.publish_clock(obs.time)
                next_clock += CLOCK_PERIOD
            self._keep_in_step(obs.time)
            obs = self.world.step(command)
            t = obs.time
            if cfg.pace > 0:
                wallclock.sleep(max(0.0, paced_from + t / cfg.pace - wallclock.monotonic()))
            self.record.sim_time = t
            self.record.distance += math.hypot(obs.x - last_xy[0], obs.y - last_xy[1])
            last_xy = (obs.x, obs.y)

            replan = force = False
            surprised = self._learn(self._labeler.update(obs))
            forward = command[0] + command[1] > 0
            if obs.bump is not None:
                surprised |= self._on_bump(obs.bump, t)
            moving = max(abs(command[0]), abs(command[1])) > 0.1
            stuck = self._stuck.update(t, obs.x, obs.y, obs.yaw, moving)
            if t >= recover_until and (stuck or (obs.bump is not None and forward)):
                escape = self._on_stuck(obs) if stuck else ESCAPES[0]
                recover_until, backed_from = t + escape[1], (obs.x, obs.y)
                recovery = tuple(cfg.cruise_speed * v for v in escape[0])
                replan = force = True
            elif t < recover_until and math.hypot(obs.x - backed_from[0],
                                                  obs.y - backed_from[1]) >= RECOVERY_DISTANCE:
                recover_until = t
            if surprised and t >= next_surprise:
                replan |= self._refresh_belief(t)
                next_surprise = t + SURPRISE_PERIOD
            gx, gy = self.goals[goal]
            if math.hypot(obs.x - gx, obs.y - gy) <= cfg.goal_radius:
                self.record.goal_times.append(round(t, 3))
                self.telemetry.event(t, f"reached goal {goal + 1}/{len(self.goals)}")
                goal += 1
                if goal == len(self.goals):
                    break
                replan = force = True
            if self.gossip is not None and t >= next_share:
                self._share(t)
                next_share += cfg.share_period
            if t >= next_replan:
                replan |= self._refresh_belief(t)
                next_replan += cfg.replan_period
            if t >= recover_until and self._follower.off_path > OFF_PATH:
                replan = force = True
            if replan:
                self._replan(obs, goal, force)
            if t < recover_until:
                command = recovery
            else:
                command = self._follower.command(obs.x, obs.y, obs.yaw)
            if t >= next_log:
                self._telemetry_tick(obs)
                next_log += cfg.telemetry_period
            if t >= next_ckpt:
                self._checkpoint()
                next_ckpt += cfg.checkpoint_period
            if t >= next_progress:
                self.progress({"robot": cfg.robot, "t": round(t, 1), "goals": goal,
                               "of": len(self.goals), "samples": self.record.samples,
                               "adopted": self.record.trees_adopted})
                next_progress += PROGRESS_PERIOD
        self.record.finished = goal == len(self.goals)
        self.record.status = ("finished" if self.record.finished else
                              "terminated" if self._stop else "time_limit")
        # no last bundle at the finish: its time is off the share grid, so whether a peer got it
        # before it saw this robot leave would depend on timing (its last share was on the grid)
        self._knowledge = ()
        self._refresh_belief(self.record.sim_time)

    # -- learning and belief --------------------------------------------------------------

    def _learn(self, samples: list[tuple[tuple[int, int], float]]) -> bool:
        """Learn from measured cells; True if one of them was not what the robot believed."""
        if not samples:
            return False
        cells = np.array([cell for cell, _ in samples], dtype=int)
        labels = np.array([label for _, label in samples], dtype=float)
        rows, cols = cells[:, 0], cells[:, 1]
        self._blocked[rows[labels == 0.0], cols[labels == 0.0]] = True
        self.record.samples += len(samples)
        if not self.learns:
            return False
        self._measured[rows, cols] = labels
        self.forest.learn_many(self.world.features(cells), labels)
        return bool(np.any(self._believed[rows, cols] != labels))

    def _on_stuck(self, obs) -> tuple[tuple[float, float], float]:
        """Count it, and pick the escape: back off first; stuck again at the same spot, spin one
        way, then the other (a robot wedged in a pocket may be freed by turning)."""
        self.record.stuck += 1
        last = self.record.stuck_at[-1] if self.record.stuck_at else None
        again = last is not None and math.hypot(obs.x - last[1], obs.y - last[2]) < 0.5
        self._escapes = self._escapes + 1 if again else 0
        if len(self.record.stuck_at) < MAX_STUCK_LOG:
            self.record.stuck_at.append((round(obs.time, 2), round(obs.x, 2), round(obs.y, 2),
                                         round(obs.yaw, 2)))
        self._stuck.reset()
        escape = ESCAPES[self._escapes % len(ESCAPES)]
        self.telemetry.event(obs.time, f"stuck at cell {tuple(obs.cell)}: escape {escape[0]}")
        return escape

    def _on_bump(self, cell: tuple[int, int], t: float) -> bool:
        """A wall felt by the bumper: a class-0 sample, once per cell; True if it was news."""
        if self._blocked[cell]:
            return False
        self.record.bumps += 1
        self.telemetry.event(t, f"bumped into cell {cell}: marked blocked")
        return self._learn([self._labeler.blocked(cell)]) or True

    def _refresh_belief(self, t: float) -> bool:
        """Recompute every cell's crossing cost from what this robot knows now; True if it
        changed enough to replan (a wall appeared or went, or a cell's cost changed by half)."""
        knowledge = (self.forest.n_seen, self.record.trees_adopted, int(self._blocked.sum()))
        if knowledge == self._knowledge:
            return False
        self._knowledge = knowledge
        previous = self._costs
        if self.cfg.mode == "oracle":
            self._costs = truth.oracle_costs(self.map)
            believed = np.asarray(self.map.kp, dtype=float)
        elif self.learns and self.forest.n_seen > 0:
            proba = self._belief_proba()
            believed = self._kp[np.argmax(proba, axis=1)].reshape(self.map.shape)
            known = ~np.isnan(self._measured)
            believed = np.where(known, self._measured, believed)
            with np.errstate(divide="ignore"):
                measured_cost = 1.0 / self._measured
            self._costs = np.where(known, measured_cost,
                                   cell_costs(proba, self._kp).reshape(self.map.shape))
            self.telemetry.belief(t, (proba @ self._kp).reshape(self.map.shape))
        else:
            self._costs = np.ones(self.map.shape)
            believed = np.ones(self.map.shape)
        self._believed = believed
        self._costs = with_clearance(np.where(self._blocked, np.inf, self._costs))
        self.record.accuracy.append((round(t, 3), round(truth.belief_accuracy(self.map, believed),
                                                       4)))
        walls = np.isinf(self._costs) != np.isinf(previous)
        with np.errstate(invalid="ignore"):
            ratio = self._costs / previous
        moved = np.isfinite(ratio) & ((ratio > 1.5) | (ratio < 1 / 1.5))
        return bool(walls.any() or moved.mean() > REPLAN_CHANGE)

    def _belief_proba(self) -> np.ndarray:
        """P(class) of every cell, columns in KP_CLASSES order (unseen classes get 0)."""
        raw = self.forest.predict_proba_many(self.world.features(self._cells))
        proba = np.zeros((len(self._cells), len(self._kp)))
        for column, label in enumerate(self.forest.classes_):
            proba[:, int(np.argmin(np.abs(self._kp - float(label))))] += raw[:, column]
        return proba

    # -- planning -------------------------------------------------------------------------

    def _replan(self, obs, goal: int, force: bool) -> None:
        """Plan to the goal on the current costs. Unless ``force``d (a new goal, stuck, off the
        path), keep the current path while it is passable and the new one, with the time to turn
        onto it, is not ``SWITCH_GAIN`` cheaper: a belief that shifts a little at every learned
        sample or adopted tree would otherwise swap between near-equal routes and leave the robot
        dithering between them, and on slow ground each turn on the spot is slow too."""
        if goal >= len(self.goals):
            return
        start = tuple(int(v) for v in obs.cell)
        target = tuple(int(v) for v in self.map.cell_of(np.array(self.goals[goal])))
        costs = self._costs.copy()
        costs[target] = min(costs[target], 50.0) if np.isfinite(costs[target]) else 50.0
        for attempt in (costs, np.where(np.isinf(costs) & ~self._blocked, 100.0, costs),
                        np.where(np.isinf(costs), 100.0, costs)):
            try:
                cells = plan(attempt, start, target)
                break
            except NoPath:
                continue
        else:
            cells = [start, target]
        if not force and self._path:
            near = int(np.argmin([max(abs(r - start[0]), abs(c - start[1]))
                                  for r, c in self._path]))
            kept = [start] + self._path[near:]
            keep = path_cost(attempt, kept) + self._turn_cost(obs, kept, attempt)
            switch = path_cost(attempt, cells) + self._turn_cost(obs, cells, attempt)
            if keep * (1.0 - SWITCH_GAIN) <= switch:
                return
        self.record.replans += 1
        self._path = cells
        centres = np.asarray(self.map.cell_center(np.array([c[0] for c in cells]),
                                                  np.array([c[1] for c in cells])))
        waypoints = np.vstack([[obs.x, obs.y], centres[1:-1], [self.goals[goal]]])
        self._follower.set_path([tuple(p) for p in waypoints])
        self.telemetry.path(obs.time, waypoints)

    def _turn_cost(self, obs, cells: list[tuple[int, int]], costs: np.ndarray) -> float:
        """The time to turn on the spot toward ``cells`` (their third cell), in the units of
        :func:`path_cost`, at the believed cost of the cell the robot is in."""
        if len(cells) < 2:
            return 0.0
        r, c = cells[min(2, len(cells) - 1)]
        tx, ty = self.map.cell_center(np.array(r), np.array(c))
        here = costs[tuple(int(v) for v in obs.cell)]
        slowness = float(here) if np.isfinite(here) else 1.0
        metres = self._follower.turn_distance(obs.x, obs.y, obs.yaw, float(tx), float(ty))
        return metres / self.map.cell_size * slowness

    # -- sharing --------------------------------------------------------------------------

    def _share(self, t: float) -> None:
        """Send the fittest trees, wait until every live peer has reached ``t``, adopt theirs."""
        if self.learns:
            self._publish(t)
        self.gossip.publish_clock(t)
        self._wait_until(lambda clocks: all(c >= t for c in clocks), t)
        self._pending += self.gossip.take_trees()
        # adopt what peers sent one share period ago, in an order fixed by the offers: a bundle
        # sent at this very instant may still be on its way while the peer's clock is here, and
        # runs must not depend on which came first
        ripe = t - self.cfg.share_period + 1e-6
        due = sorted((o for o in self._pending if o.get("sim_time", 0.0) <= ripe),
                     key=lambda o: (o.get("sim_time", 0.0), str(o.get("sender"))))
        self._pending = [o for o in self._pending if o.get("sim_time", 0.0) > ripe]
        for offer in due:
            self._adopt(offer, t)
        alive_foreign = sum(1 for s in self.forest.stats() if s["origin"] != "self")
        self.record.trees_culled = max(0, self.record.trees_adopted - alive_foreign)
        self.record.network = self.gossip.counters()

    def _publish(self, t: float) -> None:
        if self.forest.n_seen == 0:
            return
        # its own fittest trees: a peer's trees reached every peer from that peer already, and
        # sending them on again would only flood the others with variants of the same knowledge
        own = [m for m in self.forest.fittest(self.forest.n_trees) if m.origin == "self"]
        offers = [{"tree": m.tree.to_dict(), "fitness": float(m.fitness), "origin": self.id,
                   "age": int(m.age), "samples": {"x": m.samples[0], "y": m.samples[1]}}
                  for m in own[: self.cfg.share_trees]]
        if offers:
            self.gossip.publish_trees(offers, t)
            self.record.trees_sent += len(offers)

    def _peer(self, peer: str) -> dict[str, Any]:
        """What this robot saw of one peer: the sim times it joined and left (as seen here), the
        trees taken from it and adopted, and the sim time of its latest offer taken."""
        return self.record.peers.setdefault(peer, {"joined": [], "left": [], "received": 0,
                                                   "adopted": 0, "last_offer": None})

    def _adopt(self, offer: dict[str, Any], t: float) -> None:
        self.record.trees_received += 1
        peer = self._peer(str(offer.get("sender")))
        peer["received"] += 1
        peer["last_offer"] = round(float(offer.get("sim_time", 0.0)), 3)
        if not self.learns or offer.get("origin") == self.id:
            return
        try:
            tree = Tree.from_dict(offer["tree"])
        except (TreeFormatError, KeyError, TypeError) as exc:
            self.record.trees_rejected += 1
            self.telemetry.event(t, f"rejected a tree from {offer.get('sender')}: {exc}")
            return
        key = _tree_key(offer["tree"])
        if key in self._seen_trees:
            return
        self._seen_trees.add(key)
        samples = offer.get("samples")
        origin = str(offer.get("sender"))  # its signer: the network checked both
        if not self._quota.allows(origin, t):
            return
        if self.forest.adopt(tree, origin=origin,
                             samples=None if samples is None else (samples["x"], samples["y"])):
            self._quota.spend(origin, t)
            self.record.trees_adopted += 1
            peer["adopted"] += 1
            self.record.adoptions.append((round(t, 3), round(wallclock.time(), 3)))
            self.telemetry.event(t, f"adopted a tree from {offer.get('origin')}")

    def _wait_for_peers_to_join(self) -> None:
        if self.gossip is None or self.expect_peers <= 0:
            return
        deadline = wallclock.monotonic() + STARTUP_WAIT
        while len(self.gossip.peers()) < self.expect_peers and wallclock.monotonic() < deadline:
            wallclock.sleep(0.01)

    def _keep_in_step(self, t: float) -> None:
        """Never run more than ``lag_bound`` sim seconds ahead of the slowest live peer."""
        if self.gossip is None:
            return
        ahead = t + self.world.control_period - self.cfg.lag_bound
        self._wait_until(lambda clocks: all(c >= ahead for c in clocks), t)

    def _wait_until(self, ready: Callable[[list[float]], bool], t: float) -> None:
        """Block until ``ready(clocks of the live peers)``; a peer that leaves stops counting.

        While waiting it repeats its own clock (``t``): a peer that joined or came back since the
        last tick would otherwise never hear it, and each would wait for the other."""
        deadline = None
        next_tick = wallclock.monotonic() + RETICK_WALL
        while True:
            clocks = self.gossip.peer_clocks()
            members = self.gossip.peers()
            if members != self._members:
                self._membership_changed(members, t)
            # a member not heard yet (just joined or back) holds this one back, but has no lag
            live = [clocks.get(p, 0.0) for p in members]
            heard = [clocks[p] for p in members if p in clocks]
            if heard:
                self.record.max_lag = max(self.record.max_lag, t - min(heard))
            if ready(live) or self._stop:
                return
            now = wallclock.monotonic()
            deadline = deadline or now + PEER_WAIT
            if now > deadline:
                self.record.peer_waits += 1
                return
            if now >= next_tick:
                self.gossip.publish_clock(t)
                next_tick = now + RETICK_WALL
            wallclock.sleep(0.0005)

    def _membership_changed(self, members: set[str], t: float) -> None:
        """Note who joined and who left, in the record and as a progress line."""
        for change, peers in (("joined", members - self._members),
                              ("left", self._members - members)):
            for peer in sorted(peers):
                self._peer(peer)[change].append(round(t, 3))
                self.telemetry.event(t, f"{peer} {change}")
                self.progress({"robot": self.cfg.robot, "t": round(t, 2), "peer": peer,
                               "event": change})
        self._members = set(members)

    # -- persistence, telemetry -----------------------------------------------------------

    def _on_sigterm(self, signum, frame) -> None:
        self._stop = True

    def _checkpoint(self) -> None:
        if self.out_dir is None:
            return
        if self.learns:
            checkpoint.save(self._checkpoint_path(), self.forest.state_dict())
        self._save()

    def _checkpoint_path(self) -> Path:
        return self.out_dir / f"robot{self.cfg.robot}.forest"

    def _resume(self) -> None:
        path = self._checkpoint_path() if self.out_dir else None
        if path is not None and path.exists():
            self.forest = EvolutionaryForest.from_state(checkpoint.load(path))

    def _save(self) -> None:
        if self.out_dir is None:
            return
        if self.learns and self.record.status != "running":
            checkpoint.save(self._checkpoint_path(), self.forest.state_dict())
        path = self.out_dir / f"robot{self.cfg.robot}.json"
        tmp = path.with_name(path.name + ".tmp")
        tmp.write_text(json.dumps(self.record.__dict__, indent=1))
        tmp.replace(path)

    def _telemetry_terrain(self) -> None:
        colours = (np.clip(self.map.appearance[..., :3], 0, 1) * 255).astype(np.uint8)
        self.telemetry.terrain(colours, self.map.origin, self.map.cell_size)

    def _telemetry_tick(self, obs) -> None:
        self.telemetry.pose(obs.time, obs.x, obs.y, obs.yaw)
        if self.gossip is not None:
            self.gossip.publish_pose(obs.time, obs.x, obs.y, obs.yaw)
        if not (self.learns and self.recording) or obs.time < self._next_forest_log:
            return
        self._next_forest_log = obs.time + FOREST_LOG_PERIOD
        stats = self.forest.stats()
        if stats:
            fitness = [s["fitness"] for s in stats]
            size = float(np.mean([s["nodes"] for s in stats]))
            self.telemetry.forest(obs.time, max(fitness), float(np.mean(fitness)), size)


def robot_seeds(seed: int, robot: int) -> tuple[int, int]:
    """The world's and the forest's seeds of one robot of a run: distinct, and fixed by both."""
    world, forest = np.random.SeedSequence([seed, robot]).generate_state(2)
    return int(world), int(forest)


def _tree_key(tree: dict[str, Any]) -> str:
    """Identity of a tree's structure: the same splits are the same knowledge."""
    digest = hashlib.blake2b(digest_size=16)
    digest.update(np.asarray(tree["feature"]).tobytes())
    digest.update(np.asarray(tree["threshold"]).tobytes())
    digest.update(repr(tree["features"]).encode())
    return digest.hexdigest()
