"""The robot's loop: step the world, label what it crossed, learn, replan, drive, share.

One :class:`Agent` is one robot. Its world, network and telemetry are handed in, so the loop
imports no transport: ``gossip`` is anything with the :class:`~swarm.agent.gossip.Gossip` methods
(``None`` for a robot alone). Everything runs on sim time; peers are kept in step by the lag bound
and by a barrier at every share instant, so that results depend on seeds, not machine speed.
"""

from __future__ import annotations

import json
import math
import signal
import time as wallclock
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from swarm.agent import checkpoint
from swarm.agent.adoption import AdoptionQuota
from swarm.agent.controller import PathFollower, Recovery
from swarm.agent.forest import ADOPTED, EvolutionaryForest
from swarm.agent.gossip import Gossip, Lockstep
from swarm.agent.planner import PLANNERS, cell_costs, route, with_clearance
from swarm.agent.radio import VERDICTS, Fanout, Radio
from swarm.agent.reputation import Reputation
from swarm.agent.telemetry import NullRecorder, Telemetry
from swarm.agent.tree import Tree, TreeFormatError
from swarm.config import AgentConfig
from swarm.files import write_atomic
from swarm.world.labels import Labeler
from swarm.world.task import belief_accuracy, oracle_costs
from swarm.world.terrain import KP_CLASSES, TERRAIN_TYPES

MAX_STUCK_LOG = 50          # stuck events whose (t, x, y, yaw) the record keeps
GROUND_BELIEF_EVERY = 10.0   # sim s between the record's notes of the belief on each ground type
SHARE_XY_KEPT = 10          # share periods for which it keeps where it was (a bundle is due after
#                             one; an older one, from a peer released from the lockstep, is judged
#                             by where the robot is now)


class Every:
    """A sim-time schedule: due at ``start`` and then every ``period`` (on its grid, whenever the
    check comes); with ``after_use``, next due ``period`` after it was last used instead."""

    def __init__(self, period: float, start: float = 0.0, after_use: bool = False) -> None:
        self.period, self.next, self.after_use = period, start, after_use

    def due(self, t: float) -> bool:
        if t < self.next:
            return False
        self.next = t + self.period if self.after_use else self.next + self.period
        return True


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
    refused: dict[str, int] = field(default_factory=dict)  # trees turned away, by reason
    adoptions: list[tuple[float, float]] = field(default_factory=list)  # (sim t, unix time)
    max_lag: float = 0.0
    peers: dict[str, dict[str, Any]] = field(default_factory=dict)  # per peer: see Agent._peer
    # kept: no peer was released from the lockstep; events: each release and return (Lockstep)
    determinism: dict[str, Any] = field(default_factory=lambda: {"kept": True, "events": []})
    accuracy: list[tuple[float, float]] = field(default_factory=list)
    #: (sim t, {true ground type: mean believed Kp of its cells}) at the first belief of each
    #: GROUND_BELIEF_EVERY sim s: what the robot made of each kind of ground, and when
    ground_belief: list[tuple[float, dict[str, float]]] = field(default_factory=list)
    time_on: dict[str, float] = field(default_factory=dict)  # sim s on each true ground type
    network: dict[str, int] = field(default_factory=dict)
    #: the radio: comm_range (m, None: unlimited), message_loss, and trees by verdict
    radio: dict[str, Any] = field(default_factory=dict)
    wall_time: float = 0.0
    status: str = "running"
    resumed: list[dict[str, Any]] = field(default_factory=list)  # see Agent._resume; in the JSON
    # only when it resumed, so that a run that never stopped writes the record it always did


class Agent:
    """One robot: ``run()`` drives it through its goals and returns its :class:`Record`."""

    def __init__(
        self,
        cfg: AgentConfig,
        world: Any,
        gossip: Gossip | None = None,
        recorder: Telemetry | None = None,
        out_dir: str | Path | None = None,
        resume: bool = False,
        expect_peers: int = 0,
        progress: Callable[[dict[str, Any]], None] | None = None,
    ) -> None:
        self.cfg = cfg
        self.world = world
        self.map = world.map
        self.gossip = gossip if cfg.how.shares else None
        self.telemetry = recorder or NullRecorder()
        self.recording = recorder is not None
        self.out_dir = Path(out_dir) if out_dir else None
        self.expect_peers = expect_peers
        self.progress = progress or (lambda line: None)
        self.id = gossip.agent_id if gossip is not None else f"robot{cfg.robot}"
        self.learns = cfg.how.learns
        self.forest = EvolutionaryForest(seed=robot_seeds(cfg.seed, cfg.robot)[1],
                                         **cfg.forest_params())
        self.task = self.map.task_for(cfg.robot + 1).with_limits(cfg.goal_radius, cfg.time_limit)
        self.goals = self.task.goals[cfg.robot]
        self.record = Record(robot=cfg.robot, mode=cfg.mode, map=self.map.name, seed=cfg.seed,
                             goals=len(self.goals))
        self._init_belief()
        self._follower = PathFollower(wheel_base=world.wheel_base,
                                      max_wheel_speed=cfg.cruise_speed)
        self._recovery = Recovery(cfg.cruise_speed)
        self._labeler = Labeler()
        self.planner = PLANNERS[cfg.planner]()
        self._path: list[tuple[int, int]] = []      # the cells of the path being followed
        self._init_sharing()
        self._init_loop()
        self._stop = False
        self._resumed = False
        if resume:
            self._resume()

    def _init_sharing(self) -> None:
        """What it shares and takes: trees seen, the adoption quota, offers not yet due, the
        radio, and the lockstep with its peers."""
        cfg = self.cfg
        self._seen_trees: set[str] = set()
        self._quota = AdoptionQuota(per_share=cfg.share_trees)
        self._trust = Reputation(cfg.trust_threshold, cfg.trust_proof)
        self._pending: list[dict[str, Any]] = []
        self.fanout = Fanout(cfg.fanout, self.gossip.roster() if self.gossip else [],
                             cfg.share_period)
        self.radio = Radio(cfg.comm_range, cfg.message_loss, cfg.seed, self.id, self.fanout)
        self._share_xy: dict[int, tuple[float, float]] = {}  # where it was at each share (ms)
        self.record.radio = {"comm_range": cfg.comm_range if math.isfinite(cfg.comm_range)
                             else None, "message_loss": cfg.message_loss,
                             "fanout": cfg.fanout,
                             **dict.fromkeys(VERDICTS, 0)}
        if self.gossip is not None:
            self.gossip.skip_trees(self._seen_trees)
            self.gossip.expect_bundles(self._sent_here)
        self.lockstep = None if self.gossip is None else Lockstep(
            self.gossip, cfg.lag_bound, cfg.clock_period, cfg.peer_grace,
            startup_grace=cfg.startup_wait, on_change=self._membership_changed,
            stopped=lambda: self._stop, fanout=self.fanout)

    def _init_loop(self) -> None:
        """The loop's state: the goal, the next command, where it was, and its timers."""
        cfg = self.cfg
        self._goal = 0                              # the goal it is heading for
        self._command = (0.0, 0.0)                  # the wheel speeds of the next step
        self._xy = (0.0, 0.0)                       # where it was after the last step
        self._every = {name: Every(period) for name, period in (
            ("share", cfg.share_period), ("replan", cfg.replan_period),
            ("telemetry", cfg.telemetry_period), ("checkpoint", cfg.checkpoint_period),
            ("progress", cfg.progress_period), ("pose", cfg.pose_period))}
        self._every["surprise"] = Every(cfg.surprise_period, after_use=True)
        self._every["forest_log"] = Every(cfg.forest_log_period, after_use=True)

    def _init_belief(self) -> None:
        """What it knows of the map before it moves: nothing measured, every cell passable."""
        rows, cols = self.map.shape
        self._cells = np.stack(np.meshgrid(np.arange(rows), np.arange(cols), indexing="ij"),
                               axis=-1).reshape(-1, 2)
        self._kp = np.asarray(KP_CLASSES, dtype=float)
        self._blocked = np.zeros(self.map.shape, dtype=bool)  # felt by the bumper
        self._measured = np.full(self.map.shape, np.nan)      # the class this robot measured
        self._believed = np.ones(self.map.shape)
        self._knowledge: tuple[int, ...] = ()      # what the belief was last computed from
        masks = ((t.name, self.map.types == k) for k, t in enumerate(TERRAIN_TYPES))
        self._grounds = [(name, cells) for name, cells in masks if cells.any()]
        self._costs = np.ones(self.map.shape)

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
        obs = self.world.observe() if self._resumed else self.world.reset()
        self._telemetry_terrain()
        if self.lockstep is not None and self.expect_peers > 0:
            # a resumed robot's peers are running (heard within milliseconds) or ended while it
            # was down (they never appear): it waits for them no longer than a peer's grace
            self.lockstep.join(self.expect_peers,
                               self.cfg.peer_grace if self._resumed else self.cfg.startup_wait)
        if not self._resumed:
            self._xy = (obs.x, obs.y)
            self._refresh_belief(obs.time)
            self._replan(obs, force=True)
        paced_from = wallclock.monotonic()
        while (self._goal < len(self.goals) and obs.time < self.task.time_limit
               and not self._stop):
            if self.lockstep is not None:
                self.lockstep.advance(obs.time, self.world.control_period)
            obs = self.world.step(self._command)
            if self.cfg.pace > 0:
                wallclock.sleep(max(0.0, paced_from + obs.time / self.cfg.pace
                                    - wallclock.monotonic()))
            if self._tick(obs):
                break
        self._checkpoint()          # where it stopped (SIGTERM too): --resume goes on from here
        self._finish()

    def _tick(self, obs) -> bool:
        """Everything a control period does after the world stepped; True at the last goal."""
        t = obs.time
        self.record.sim_time = t
        self.record.distance += math.hypot(obs.x - self._xy[0], obs.y - self._xy[1])
        self._xy = (obs.x, obs.y)
        self._count_ground(obs)
        surprised = self._sense(obs)
        replan = force = self._recover(obs)
        if surprised and self._every["surprise"].due(t):
            replan |= self._refresh_belief(t)
        if self.task.reached(self.cfg.robot, self._goal, obs.x, obs.y):
            if self._reach_goal(t):
                return True
            replan = force = True
        if self.gossip is not None and self._every["share"].due(t):
            self._share(t)
        if self._every["replan"].due(t):
            replan |= self._refresh_belief(t)
        if not self._recovery.active(t) and self._follower.off_path > self.cfg.off_path:
            replan = force = True
        if replan:
            self._replan(obs, force)
        self._command = (self._recovery.command if self._recovery.active(t)
                         else self._follower.command(obs.x, obs.y, obs.yaw))
        self._report(obs)
        return False

    def _count_ground(self, obs) -> None:
        """Add the control period to the sim time spent on the ground the robot is on (its true
        type): where a run's time went, beside an oracle's. The cell is on the map: the world
        raises when a robot leaves it."""
        name = TERRAIN_TYPES[self.map.types[obs.cell]].name
        on = self.record.time_on
        on[name] = round(on.get(name, 0.0) + self.world.control_period, 3)

    def _sense(self, obs) -> bool:
        """Learn what it measured and what its bumper felt; True if something surprised it."""
        surprised = self._learn(self._labeler.update(obs))
        if obs.bump is not None:
            surprised |= self._on_bump(obs.bump, obs.time)
        return surprised

    def _recover(self, obs) -> bool:
        """Start an escape when stuck or bumped (True: replan), end one when it is free."""
        started = self._recovery.update(obs.time, obs.x, obs.y, obs.yaw, obs.bump is not None,
                                        self._command)
        if started == "stuck":
            self._on_stuck(obs)
        return started is not None

    def _reach_goal(self, t: float) -> bool:
        """Note the goal reached; True if it was the last."""
        self.record.goal_times.append(round(t, 3))
        self.telemetry.event(t, f"reached goal {self._goal + 1}/{len(self.goals)}")
        self._goal += 1
        self.telemetry.goal_reached(t, self._goal)
        return self._goal == len(self.goals)

    def _report(self, obs) -> None:
        """Telemetry, checkpoint and progress line, each when due."""
        t = obs.time
        if self._every["telemetry"].due(t):
            self._telemetry_tick(obs)
        if self._every["progress"].due(t):
            self.progress({"robot": self.cfg.robot, "t": round(t, 1), "goals": self._goal,
                           "of": len(self.goals), "samples": self.record.samples,
                           "adopted": self.record.trees_adopted})
        if self._every["checkpoint"].due(t):   # last: it holds the whole control period
            self._checkpoint()

    def _finish(self) -> None:
        self.record.finished = self._goal == len(self.goals)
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

    def _on_stuck(self, obs) -> None:
        """Count it and keep where (the escape is the recovery's choice)."""
        self.record.stuck += 1
        if len(self.record.stuck_at) < MAX_STUCK_LOG:
            self.record.stuck_at.append((round(obs.time, 2), round(obs.x, 2), round(obs.y, 2),
                                         round(obs.yaw, 2)))
        escape = self._recovery.command
        self.telemetry.event(obs.time, f"stuck at cell {tuple(obs.cell)}: escape {escape}")

    def _on_bump(self, cell: tuple[int, int], t: float) -> bool:
        """A wall felt by the bumper: a class-0 sample, once per cell; True if it was news."""
        if self._blocked[cell]:
            return False
        self.record.bumps += 1
        self.telemetry.event(t, f"bumped into cell {cell}: marked blocked")
        return self._learn([self._labeler.blocked(cell)] * self.cfg.bump_samples) or True

    def _refresh_belief(self, t: float) -> bool:
        """Recompute every cell's crossing cost from what this robot knows now; True if it
        changed enough to replan (a wall appeared or went, or a cell's cost changed by half)."""
        knowledge = (self.forest.n_seen, self.record.trees_adopted, int(self._blocked.sum()))
        if knowledge == self._knowledge:
            return False
        self._knowledge = knowledge
        previous = self._costs
        if self.cfg.how.oracle:
            self._costs = oracle_costs(self.map)
            believed = np.asarray(self.map.kp, dtype=float)
        elif self.learns and self.forest.n_seen > 0:
            proba = self._belief_proba()
            believed = self._kp[np.argmax(proba, axis=1)].reshape(self.map.shape)
            known = ~np.isnan(self._measured)
            believed = np.where(known, self._measured, believed)
            with np.errstate(divide="ignore"):
                measured_cost = 1.0 / self._measured
            self._costs = np.where(known, measured_cost,
                                   cell_costs(proba, self._kp, self.cfg.blocked_above,
                                              self.cfg.risk_penalty).reshape(self.map.shape))
            self.telemetry.belief(t, (proba @ self._kp).reshape(self.map.shape))
        else:
            self._costs = np.ones(self.map.shape)
            believed = np.ones(self.map.shape)
        self._believed = believed
        self._costs = with_clearance(np.where(self._blocked, np.inf, self._costs),
                                     self.cfg.wall_clearance)
        self.record.accuracy.append((round(t, 3), round(belief_accuracy(self.map, believed), 4)))
        self._note_ground_belief(t, believed)
        walls = np.isinf(self._costs) != np.isinf(previous)
        with np.errstate(invalid="ignore"):
            ratio = self._costs / previous
        moved = np.isfinite(ratio) & ((ratio > 1.5) | (ratio < 1 / 1.5))
        return bool(walls.any() or moved.mean() > self.cfg.replan_change)

    def _note_ground_belief(self, t: float, believed: np.ndarray) -> None:
        noted = self.record.ground_belief
        if noted and t // GROUND_BELIEF_EVERY <= noted[-1][0] // GROUND_BELIEF_EVERY:
            return
        noted.append((round(t, 3), {name: round(float(believed[cells].mean()), 3)
                                    for name, cells in self._grounds}))

    def _belief_proba(self) -> np.ndarray:
        """P(class) of every cell, columns in KP_CLASSES order (unseen classes get 0)."""
        raw = self.forest.predict_proba_many(self.world.features(self._cells))
        proba = np.zeros((len(self._cells), len(self._kp)))
        for column, label in enumerate(self.forest.classes_):
            proba[:, int(np.argmin(np.abs(self._kp - float(label))))] += raw[:, column]
        return proba

    # -- planning -------------------------------------------------------------------------

    def _replan(self, obs, force: bool) -> None:
        """Plan to the goal on the current costs. Unless ``force``d (a new goal, stuck, off the
        path), keep the current path while it is passable and the new one, with the time to turn
        onto it, is not ``switch_gain`` cheaper: a belief that shifts a little at every learned
        sample or adopted tree would otherwise swap between near-equal routes and leave the robot
        dithering between them, and on slow ground each turn on the spot is slow too."""
        goal = self._goal
        if goal >= len(self.goals):
            return
        start = tuple(int(v) for v in obs.cell)
        target = tuple(int(v) for v in self.map.cell_of(np.array(self.goals[goal])))
        cells, attempt = route(self.planner, self._costs, self._blocked, start, target,
                               again=not force)
        if not force and self._path:
            near = int(np.argmin([max(abs(r - start[0]), abs(c - start[1]))
                                  for r, c in self._path]))
            kept = [start] + self._path[near:]
            keep = self.planner.cost(attempt, kept) + self._turn_cost(obs, kept, attempt)
            switch = self.planner.cost(attempt, cells) + self._turn_cost(obs, cells, attempt)
            if keep * (1.0 - self.cfg.switch_gain) <= switch:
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
        :meth:`Planner.cost`, at the believed cost of the cell the robot is in."""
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
        self._share_xy[_ms(t)] = self._xy
        oldest = _ms(t - SHARE_XY_KEPT * self.cfg.share_period)
        self._share_xy = {ms: xy for ms, xy in self._share_xy.items() if ms >= oldest}
        sent = self.learns and self._publish(t)
        self.lockstep.meet(t, told=sent)  # a bundle sent is the tick of this instant
        if self._resumed and "peers_ahead" not in self.record.resumed[-1]:
            clocks = sorted(self.gossip.peer_clocks().items())
            self.record.resumed[-1]["peers_ahead"] = {p: round(c - t, 3) for p, c in clocks}
        self._pending += self.gossip.take_trees()
        # adopt what peers sent one share period ago, in an order fixed by the offers: a bundle
        # sent at this very instant may still be on its way while the peer's clock is here, and
        # runs must not depend on which came first
        ripe = t - self.cfg.share_period + 1e-6
        due = sorted((o for o in self._pending if o.get("sim_time", 0.0) <= ripe),
                     key=lambda o: (o.get("sim_time", 0.0), str(o.get("sender"))))
        self._pending = [o for o in self._pending if o.get("sim_time", 0.0) > ripe]
        for offer in due:
            if self._hears(offer):
                self._adopt(offer, t)
        alive_foreign = sum(1 for origin in self.forest.population()[2] if origin != "self")
        self.record.trees_culled = max(0, self.record.trees_adopted - alive_foreign)
        self.record.network = self.gossip.counters()

    def _publish(self, t: float) -> bool:
        """Send its fittest trees, if it has any; whether it sent a bundle."""
        if self.forest.n_seen == 0:
            return False
        # its own fittest trees: a peer's trees reached every peer from that peer already, and
        # sending them on again would only flood the others with variants of the same knowledge
        offers = [{"tree": m.tree.to_dict(), "fitness": float(m.fitness), "origin": self.id,
                   "age": int(m.age), "samples": {"x": m.samples[0], "y": m.samples[1]}}
                  for m in self.forest.fittest(self.cfg.share_trees, origin="self")]
        if offers:
            self.gossip.publish_trees(offers, t, at=self._xy,
                                      to=self.fanout.receivers(self.id, t))
            self.record.trees_sent += len(offers)
        return bool(offers)

    def _sent_here(self, sender: str, t: float) -> bool:
        """Whether ``sender``'s bundle of the share instant ``t`` comes here."""
        return self.fanout.sends_to(sender, self.id, t)

    def _hears(self, offer: dict[str, Any]) -> bool:
        """Whether the radio heard the bundle of ``offer``: by where this robot was when it was
        sent (where it is now, for a bundle from before it ran), counted by verdict."""
        sent = float(offer.get("sim_time", 0.0))
        here = self._share_xy.get(_ms(sent), self._xy)
        verdict = self.radio.verdict(str(offer.get("sender")), sent, offer.get("at"), here)
        self.record.radio[verdict] += 1
        return verdict == "heard"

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
            key = str(offer["key"])
            if key in self._seen_trees:    # judged already (a peer sends its fittest each share)
                return
            tree = Tree.from_dict(offer["tree"])
        except (TreeFormatError, KeyError, TypeError, ValueError) as exc:
            self.record.trees_rejected += 1
            self.telemetry.event(t, f"rejected a tree from {offer.get('sender')}: {exc}")
            return
        self._seen_trees.add(key)
        samples = offer.get("samples")
        origin = str(offer.get("sender"))  # its signer: the network checked both
        if not self._quota.allows(origin, t):
            self._refused("quota")
            return
        pair = None if samples is None else (samples["x"], samples["y"])
        vouched = False
        if self.cfg.trust_proof > 0:
            refusal = self._judge(origin, tree, pair, t)
            if refusal is not None:
                self._refused(refusal)
                return
            vouched = True
        verdict = self.forest.offer(tree, origin=origin, samples=pair, vouched=vouched)
        if verdict != ADOPTED:
            self._refused(verdict)
            return
        self._quota.spend(origin, t)
        self.record.trees_adopted += 1
        peer["adopted"] += 1
        self.record.adoptions.append((round(t, 3), round(wallclock.time(), 3)))
        self.telemetry.event(t, f"adopted a tree from {offer.get('origin')}")

    def _judge(self, origin: str, tree: Tree, pair, t: float) -> str | None:
        """Why not to take ``tree`` from ``origin`` by what its samples ``pair`` claim (see
        swarm.agent.reputation), or None; an origin that has lost this robot's trust loses
        its trees too (:meth:`EvolutionaryForest.cull`)."""
        witnesses, agreed = (((), ()) if pair is None else
                             self.forest.claims(tree, *pair, radius=self.cfg.trust_radius))
        refusal = self._trust.judge(origin, witnesses, agreed,
                                    self.forest.witness_labels(witnesses))
        if refusal == "untrusted":
            culled = self.forest.cull(origin)
            if culled:
                self._peer(origin)["culled"] = self._peer(origin).get("culled", 0) + culled
                self.telemetry.event(t, f"{origin} lost trust: {culled} of its trees culled")
        return refusal or self._trust.examine(
            *((0, 0) if pair is None else
              (tree.reads(*pair), len(pair[1]), tree.contradicted(*pair))))

    def _refused(self, reason: str) -> None:
        self.record.refused[reason] = self.record.refused.get(reason, 0) + 1

    def _membership_changed(self, peer: str, change: str, t: float) -> None:
        """A peer ``joined`` or ``left``: in the record, the telemetry and a progress line."""
        self._peer(peer)[change].append(round(t, 3))
        self.telemetry.event(t, f"{peer} {change}")
        self.progress({"robot": self.cfg.robot, "t": round(t, 2), "peer": peer, "event": change})

    # -- persistence, telemetry -----------------------------------------------------------

    def _on_sigterm(self, signum, frame) -> None:
        self._stop = True

    def _checkpoint(self) -> None:
        """Save all the run depends on (:meth:`state_dict`) and the record so far."""
        if self.out_dir is None:
            return
        checkpoint.save(checkpoint.robot_path(self.out_dir, self.cfg.robot), self.state_dict())
        self._save()

    def state_dict(self) -> dict[str, Any]:
        """The robot at the end of a control period, as plain data: :meth:`load_state` on a new
        agent of the same config goes on from here as this one would."""
        lockstep = self.lockstep
        return {
            "forest": self.forest.state_dict() if self.learns else None,
            "world": self.world.get_state(),
            "record": dict(self.record.__dict__),
            "loop": {"goal": self._goal, "command": self._command, "xy": self._xy,
                     "every": {name: e.next for name, e in self._every.items()},
                     "path": self._path, "blocked": self._blocked, "measured": self._measured,
                     "believed": self._believed, "knowledge": self._knowledge,
                     "costs": self._costs},
            "follower": self._follower.state(),
            "recovery": self._recovery.state(),
            "labeler": self._labeler.state(),
            "sharing": {"seen_trees": sorted(self._seen_trees), "quota": self._quota.state(),
                        "trust": self._trust.state(),
                        "pending": self._pending,
                        "share_xy": [[ms, *xy] for ms, xy in sorted(self._share_xy.items())]},
            "lockstep": None if lockstep is None else lockstep.state(),
        }

    def load_state(self, state: dict[str, Any]) -> None:
        """Take up the run that :meth:`state_dict` saved (a key missing or a value of the wrong
        shape raises, for :func:`~swarm.agent.checkpoint.restore` to name the file)."""
        self.forest = check_state(state, self.cfg) or self.forest
        self.world.set_state(state["world"])
        self.record = Record(**state["record"])
        self.record.status = "running"
        loop = state["loop"]
        self._goal = int(loop["goal"])
        self._command = tuple(float(v) for v in loop["command"])
        self._xy = tuple(float(v) for v in loop["xy"])
        for name, due in loop["every"].items():
            self._every[name].next = float(due)
        self._path = [(int(r), int(c)) for r, c in loop["path"]]
        for name in ("blocked", "measured", "believed", "costs"):
            value = np.asarray(loop[name], dtype=getattr(self, f"_{name}").dtype)
            if value.shape != self.map.shape:
                raise ValueError(f"its {name} cells are {value.shape}, not the map's "
                                 f"{self.map.shape}")
            setattr(self, f"_{name}", value)
        self._knowledge = tuple(loop["knowledge"])
        self._follower.load_state(state["follower"])
        self._recovery.load_state(state["recovery"])
        self._labeler.load_state(state["labeler"])
        sharing = state["sharing"]
        self._seen_trees.clear()  # the same set: the gossip reads it
        self._seen_trees.update(sharing["seen_trees"])
        self._quota.load_state(sharing["quota"])
        self._trust.load_state(sharing.get("trust", {}))
        self._pending = list(sharing["pending"])
        self._share_xy = {int(ms): (float(x), float(y)) for ms, x, y in sharing["share_xy"]}
        if self.lockstep is not None and state["lockstep"] is not None:
            self.lockstep.load_state(state["lockstep"])

    def _resume(self) -> None:
        """Go on from the saved checkpoint; a missing or bad one is a
        :class:`~swarm.agent.checkpoint.CheckpointError`. The record notes each resume: the sim
        time it went on from and, at its first share instant, how far each peer had run on
        meanwhile (what it adopts from then on differs from a run without the stop by that)."""
        if self.out_dir is None:
            raise checkpoint.CheckpointError("--resume needs the run's folder")
        checkpoint.restore(checkpoint.robot_path(self.out_dir, self.cfg.robot), self.load_state)
        self.record.resumed.append({"from": round(self.record.sim_time, 3)})
        self._resumed = True

    def _save(self) -> None:
        if self.lockstep is not None:
            self.record.max_lag = self.lockstep.max_lag
            self.record.determinism = {"kept": self.lockstep.deterministic,
                                       "events": self.lockstep.events}
        if self.out_dir is None:
            return
        fields = {k: v for k, v in self.record.__dict__.items() if v or k != "resumed"}
        write_atomic(self.out_dir / f"robot{self.cfg.robot}.json",
                     json.dumps(fields, indent=1).encode())

    def _telemetry_terrain(self) -> None:
        self.telemetry.terrain(self.map)
        self.telemetry.task(self.task.starts[self.cfg.robot][:2], self.goals)

    def _telemetry_tick(self, obs) -> None:
        self.telemetry.pose(obs.time, obs.x, obs.y, obs.yaw)
        self.telemetry.learning(obs.time, self.record.accuracy[-1][1], self.record.samples,
                                self.record.trees_adopted)
        if self.gossip is not None and self.cfg.pose_period > 0 and self._every["pose"].due(
                obs.time):
            self.gossip.publish_pose(obs.time, obs.x, obs.y, obs.yaw)
        if not (self.learns and self.recording) or not self._every["forest_log"].due(obs.time):
            return
        fitness, nodes, _ = self.forest.population()
        if fitness:
            self.telemetry.forest(obs.time, max(fitness), float(np.mean(fitness)),
                                  float(np.mean(nodes)))


def check_state(state: dict[str, Any], cfg: AgentConfig) -> EvolutionaryForest | None:
    """The saved forest of a robot that learns (else None); raises (KeyError, ValueError)
    unless ``state`` has every part of a robot's checkpoint and is of the run ``cfg`` says (the
    same robot, map, mode and seed). Cheap enough to check a launch's checkpoints before any
    robot starts."""
    for part in ("world", "record", "loop", "follower", "recovery", "labeler", "sharing",
                 "lockstep"):
        state[part]
    record = state["record"]
    theirs = _run_of(record["robot"], record["map"], record["mode"], record["seed"])
    mine = _run_of(cfg.robot, cfg.map, cfg.mode, cfg.seed)
    if theirs != mine:
        raise ValueError(f"it is of {theirs}; this run is {mine}")
    if cfg.how.learns:
        if state["forest"] is None:
            raise ValueError("it holds no forest, and this robot learns")
        return EvolutionaryForest.from_state(state["forest"])
    return None


def _run_of(robot: int, map_name: str, mode: str, seed: int) -> str:
    return f"robot {robot} on {map_name}, {mode}, seed {seed}"


def robot_seeds(seed: int, robot: int) -> tuple[int, int]:
    """The world's and the forest's seeds of one robot of a run: distinct, and fixed by both."""
    world, forest = np.random.SeedSequence([seed, robot]).generate_state(2)
    return int(world), int(forest)


def _ms(t: float) -> int:
    """A sim time as whole milliseconds: share instants as dict keys."""
    return round(t * 1000)
