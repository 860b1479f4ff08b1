"""The whole agent's real-time factor beside bare physics on the same model, and where a tick's
time goes (physics, sensing, learning, planning, control, telemetry).

    .venv/bin/python benchmarks/agent_speed.py [--map bands] [--robot 0] [--mode solo]
        [--seconds 120] [--no-telemetry] [--rounds 7]

Bare physics is `mujoco.mj_step` on the agent's own model (a world of its own, wheels turning)
for the same number of physics steps. Times are this process's CPU time. The machine's speed
drifts by a tenth or more from one second to the next, so bare physics runs in turns with the
agent: each time the agent has stepped ``CHUNK`` physics steps, bare physics steps as many
(timed, and taken out of the agent's time), so that both meet the machine in the same state.
The agent runs as it ships (no timers but that one), ``--rounds`` times, and the median of the
rounds' shares is the figure. A last run with every part of a tick timed gives where the time
goes (its timers cost time too, so its own total is longer). The forest's compiled kernels are
loaded (or, the first time on a machine, compiled) before the runs and that time is printed
apart. Target: the whole agent keeps at least 60% of bare physics speed.
"""

from __future__ import annotations

import argparse
import statistics
import tempfile
import time
from collections import defaultdict
from pathlib import Path

import mujoco

import swarm.world.world as world_module
from swarm.agent import kernels
from swarm.agent.loop import Agent, Record, robot_seeds
from swarm.agent.telemetry import Recorder
from swarm.config import AgentConfig
from swarm.world.maps import Map, load_map
from swarm.world.world import World

PHYSICS_STEP = mujoco.mj_step


def timed(spent: dict[str, float], part: str, fn):
    def wrapper(*args, **kwargs):
        start = time.process_time()
        try:
            return fn(*args, **kwargs)
        finally:
            spent[part] += time.process_time() - start
    return wrapper


def cpu_seconds(fn, *args, **kwargs) -> tuple:
    """``fn``'s result and the CPU seconds this process spent in it."""
    start = time.process_time()
    result = fn(*args, **kwargs)
    return result, time.process_time() - start


def parse_args() -> argparse.Namespace:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    p.add_argument("--map", default="bands")
    p.add_argument("--robot", type=int, default=0)
    p.add_argument("--mode", default="solo")
    p.add_argument("--seconds", type=float, default=120.0, help="sim seconds of the agent run")
    p.add_argument("--no-telemetry", action="store_true")
    p.add_argument("--rounds", type=int, default=7, help="agent and bare physics runs, in turns")
    return p.parse_args()


def make_agent(args: argparse.Namespace, world_map: Map) -> tuple[World, Agent]:
    cfg = AgentConfig(map=args.map, robot=args.robot, mode=args.mode, time_limit=args.seconds)
    world = World(world_map, start=args.robot, seed=robot_seeds(0, args.robot)[0])
    folder = Path(tempfile.mkdtemp())
    recorder = None if args.no_telemetry else Recorder(folder / "bench.rrd", "bench", "robot0")
    return world, Agent(cfg, world, recorder=recorder)


def instrument(world: World, agent: Agent, spent: dict[str, float]) -> None:
    """Wrap each part of a tick so that its CPU time adds up in ``spent``."""
    agent._labeler.update = timed(spent, "sensing (labels)", agent._labeler.update)
    agent._learn = timed(spent, "learning (features + forest)", agent._learn)
    agent._refresh_belief = timed(spent, "belief (every cell's look + forest)",
                                  agent._refresh_belief)
    agent.forest.predict_proba_many = timed(spent, "vote", agent.forest.predict_proba_many)
    agent._replan = timed(spent, "planning (A*)", agent._replan)
    agent._follower.command = timed(spent, "control", agent._follower.command)
    agent._telemetry_tick = timed(spent, "telemetry", agent._telemetry_tick)
    agent._checkpoint = timed(spent, "checkpoint", agent._checkpoint)
    world.step = timed(spent, "world step", world.step)


CHUNK = 2048  # physics steps of the agent between turns of bare physics (about 30 ms of CPU)


def run_counted(agent: Agent, spent: dict[str, float], time_physics: bool = False,
                bare: World | None = None) -> tuple[Record, float]:
    """The agent's run and its CPU seconds, with every ``mj_step`` counted (in ``spent["steps"]``)
    and, if ``time_physics``, timed. With a ``bare`` world, bare physics takes its turns (its
    CPU seconds in ``spent["bare"]``, not in the agent's)."""
    step = timed(spent, "physics", PHYSICS_STEP) if time_physics else PHYSICS_STEP

    def bare_turn() -> None:
        due = int(spent["steps"] - spent["bare steps"])
        spent["bare"] += cpu_seconds(PHYSICS_STEP, bare.model, bare.data, nstep=due)[1]
        spent["bare steps"] += due

    def counted_step(model, data, nstep=1):
        step(model, data, nstep=nstep)
        spent["steps"] += nstep
        if bare is not None and spent["steps"] - spent["bare steps"] >= CHUNK:
            bare_turn()

    world_module.mujoco.mj_step = counted_step
    try:
        record, total = cpu_seconds(agent.run)
    finally:
        world_module.mujoco.mj_step = PHYSICS_STEP
    if bare is None:
        return record, total
    total -= spent["bare"]
    bare_turn()
    return record, total


def bare_world(world_map: Map, robot: int) -> World:
    """A world of the agent's model for bare physics, its wheels turning at full speed."""
    bare = World(world_map, start=robot, seed=0)
    bare.reset()
    bare.data.ctrl[:] = 1.0 / world_module.WHEEL_RADIUS
    return bare


def row(part: str, seconds: float, total: float) -> str:
    return f"  {part:36s} {seconds:7.3f} s  {100 * seconds / total:5.1f}%"


def print_breakdown(spent: dict[str, float], total: float) -> None:
    """Where a tick's time goes: physics, the rest of the world step, each wrapped part."""
    physics = spent.pop("physics")
    print(row("physics (mj_step)", physics, total))
    step_rest = spent.pop("world step") - physics
    print(row("world step beside physics", step_rest, total))
    vote = spent.pop("vote")
    for part, seconds in sorted(spent.items(), key=lambda kv: -kv[1]):
        print(row(part, seconds, total))
        if part.startswith("belief"):
            print(row("  of which the forest", vote, total))
    print(row("loop and the rest", total - physics - step_rest - sum(spent.values()), total))


def share_round(args: argparse.Namespace, world_map: Map) -> tuple[float, float, int]:
    """One round: the agent's run with bare physics in turns; the CPU seconds of each and the
    number of steps."""
    world, agent = make_agent(args, world_map)
    counted: dict[str, float] = defaultdict(float)
    total = run_counted(agent, counted, bare=bare_world(world_map, args.robot))[1]
    return total, counted["bare"], int(counted["steps"])


def main() -> None:
    args = parse_args()
    if args.rounds < 1:
        raise SystemExit("--rounds must be at least 1")
    print(f"the forest's kernels compiled or loaded in {kernels.warm():.1f} s (before the runs)")
    world_map = load_map(args.map)
    shares = []
    for k in range(args.rounds):
        total, bare_time, steps = share_round(args, world_map)
        shares.append(100 * bare_time / total)
        print(f"round {k + 1}: bare mj_step {steps / bare_time:6.0f} steps/s, whole agent "
              f"{steps / total:6.0f} steps/s: {shares[-1]:.1f}%", flush=True)

    world, agent = make_agent(args, world_map)
    spent: dict[str, float] = defaultdict(float)
    instrument(world, agent, spent)
    record, total = run_counted(agent, spent, time_physics=True)
    steps = int(spent.pop("steps"))
    print(f"map {args.map}, robot {args.robot}, mode {args.mode}: {record.sim_time:.1f} s of sim "
          f"time, {steps} physics steps, {record.samples} samples, status {record.status}")
    print(f"the agent keeps {statistics.median(shares):.1f}% of bare physics speed, median of "
          f"{args.rounds} rounds (range {min(shares):.1f} to {max(shares):.1f}%; target >= 60%)")
    print(f"\nwhere a tick's time goes (a run with every part timed: {total:.3f} s in all, "
          f"{record.sim_time / total:.1f}x real time):")
    print_breakdown(spent, total)

if __name__ == "__main__":
    main()
