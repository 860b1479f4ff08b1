"""The whole agent's real-time factor beside bare physics on the same model, and where a tick's
time goes (physics, sensing, learning, planning, control, telemetry).

    .venv/bin/python benchmarks/agent_speed.py [--map bands] [--robot 0] [--mode solo]
        [--seconds 120] [--no-telemetry]

Bare physics is `mujoco.mj_step` on the agent's own model for the same number of physics steps.
Times are this process's CPU time (on a shared machine, wall time depends on what else runs
meanwhile, and the agent and bare physics run at different moments). The forest's compiled
kernels are loaded (or, the first time on a machine, compiled) before the
run and that time is printed apart. Target: the whole agent keeps at least 60% of bare physics
speed.
"""

from __future__ import annotations

import argparse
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


def run_counted(agent: Agent, spent: dict[str, float]) -> tuple[Record, float]:
    """The agent's run and its CPU seconds, with every ``mj_step`` timed and counted."""
    timed_step = timed(spent, "physics", PHYSICS_STEP)

    def counted_step(model, data, nstep=1):
        timed_step(model, data, nstep=nstep)
        spent["steps"] += nstep

    world_module.mujoco.mj_step = counted_step
    try:
        return cpu_seconds(agent.run)
    finally:
        world_module.mujoco.mj_step = PHYSICS_STEP


def bare_seconds(world_map: Map, robot: int, steps: int) -> float:
    """CPU seconds of ``steps`` bare physics steps on the agent's model, wheels turning."""
    bare = World(world_map, start=robot, seed=0)
    bare.reset()
    bare.data.ctrl[:] = 1.0 / world_module.WHEEL_RADIUS
    return cpu_seconds(PHYSICS_STEP, bare.model, bare.data, nstep=steps)[1]


def row(part: str, seconds: float, total: float) -> str:
    return f"  {part:36s} {seconds:7.3f} s  {100 * seconds / total:5.1f}%"


def print_breakdown(spent: dict[str, float], total: float) -> None:
    """Where a tick's time goes: physics, the rest of the world step, each wrapped part."""
    physics = spent.pop("physics")
    print("\nwhere a tick's time goes:")
    print(row("physics (mj_step)", physics, total))
    step_rest = spent.pop("world step") - physics
    print(row("world step beside physics", step_rest, total))
    vote = spent.pop("vote")
    for part, seconds in sorted(spent.items(), key=lambda kv: -kv[1]):
        print(row(part, seconds, total))
        if part.startswith("belief"):
            print(row("  of which the forest", vote, total))
    print(row("loop and the rest", total - physics - step_rest - sum(spent.values()), total))


def main() -> None:
    args = parse_args()
    print(f"the forest's kernels compiled or loaded in {kernels.warm():.1f} s (before the run)")
    world_map = load_map(args.map)
    world, agent = make_agent(args, world_map)
    spent: dict[str, float] = defaultdict(float)
    instrument(world, agent, spent)
    record, total = run_counted(agent, spent)
    steps = int(spent.pop("steps"))
    sim = record.sim_time
    bare_time = bare_seconds(world_map, args.robot, steps)

    print(f"map {args.map}, robot {args.robot}, mode {args.mode}: {sim:.1f} s of sim time, "
          f"{steps} physics steps, {record.samples} samples, status {record.status}")
    print(f"bare mj_step : {steps / bare_time:9.0f} steps/s  {sim / bare_time:7.1f}x real time")
    print(f"whole agent  : {steps / total:9.0f} steps/s  {sim / total:7.1f}x real time")
    print(f"the agent keeps {100 * bare_time / total:.1f}% of bare physics speed (target >= 60%)")
    print_breakdown(spent, total)


if __name__ == "__main__":
    main()
