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

from swarm.agent import kernels
from swarm.agent.loop import Agent, robot_seeds
from swarm.agent.telemetry import Recorder
from swarm.config import AgentConfig
from swarm.world.maps import load_map
from swarm.world.world import World


def timed(spent: dict[str, float], part: str, fn):
    def wrapper(*args, **kwargs):
        start = time.process_time()
        try:
            return fn(*args, **kwargs)
        finally:
            spent[part] += time.process_time() - start
    return wrapper


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    p.add_argument("--map", default="bands")
    p.add_argument("--robot", type=int, default=0)
    p.add_argument("--mode", default="solo")
    p.add_argument("--seconds", type=float, default=120.0, help="sim seconds of the agent run")
    p.add_argument("--no-telemetry", action="store_true")
    args = p.parse_args()
    print(f"the forest's kernels compiled or loaded in {kernels.warm():.1f} s (before the run)")

    world_map = load_map(args.map)
    cfg = AgentConfig(map=args.map, robot=args.robot, mode=args.mode, time_limit=args.seconds)
    world = World(world_map, start=args.robot, seed=robot_seeds(0, args.robot)[0])
    folder = Path(tempfile.mkdtemp())
    recorder = None if args.no_telemetry else Recorder(folder / "bench.rrd", "bench", "robot0")
    agent = Agent(cfg, world, recorder=recorder)

    spent: dict[str, float] = defaultdict(float)
    physics_step = mujoco.mj_step

    def counted_step(model, data, nstep=1):
        start = time.process_time()
        physics_step(model, data, nstep=nstep)
        spent["physics"] += time.process_time() - start
        spent["steps"] += nstep

    import swarm.world.world as world_module

    world_module.mujoco.mj_step = counted_step
    world.step = timed(spent, "world step", world.step)
    agent._labeler.update = timed(spent, "sensing (labels)", agent._labeler.update)
    agent._learn = timed(spent, "learning (features + forest)", agent._learn)
    agent._refresh_belief = timed(spent, "belief (every cell's look + forest)",
                                  agent._refresh_belief)
    agent.forest.predict_proba_many = timed(spent, "vote", agent.forest.predict_proba_many)
    agent._replan = timed(spent, "planning (A*)", agent._replan)
    agent._follower.command = timed(spent, "control", agent._follower.command)
    agent._telemetry_tick = timed(spent, "telemetry", agent._telemetry_tick)
    agent._checkpoint = timed(spent, "checkpoint", agent._checkpoint)

    start = time.process_time()
    record = agent.run()
    total = time.process_time() - start
    world_module.mujoco.mj_step = physics_step
    steps = int(spent.pop("steps"))
    sim = record.sim_time

    bare = World(world_map, start=args.robot, seed=0)
    bare.reset()
    model, data = bare.model, bare.data
    data.ctrl[:] = 1.0 / world_module.WHEEL_RADIUS
    start = time.process_time()
    physics_step(model, data, nstep=steps)
    bare_time = time.process_time() - start

    print(f"map {args.map}, robot {args.robot}, mode {args.mode}: {sim:.1f} s of sim time, "
          f"{steps} physics steps, {record.samples} samples, status {record.status}")
    print(f"bare mj_step : {steps / bare_time:9.0f} steps/s  {sim / bare_time:7.1f}x real time")
    print(f"whole agent  : {steps / total:9.0f} steps/s  {sim / total:7.1f}x real time")
    print(f"the agent keeps {100 * bare_time / total:.1f}% of bare physics speed (target >= 60%)")
    physics = spent.pop("physics")
    print("\nwhere a tick's time goes:")
    print(f"  {'physics (mj_step)':36s} {physics:7.3f} s  {100 * physics / total:5.1f}%")
    step_rest = spent.pop("world step") - physics
    print(f"  {'world step beside physics':36s} {step_rest:7.3f} s  "
          f"{100 * step_rest / total:5.1f}%")
    vote = spent.pop("vote")
    for part, seconds in sorted(spent.items(), key=lambda kv: -kv[1]):
        print(f"  {part:36s} {seconds:7.3f} s  {100 * seconds / total:5.1f}%")
        if part.startswith("belief"):
            print(f"  {'  of which the forest':36s} {vote:7.3f} s  {100 * vote / total:5.1f}%")
    rest = total - physics - step_rest - sum(spent.values())
    print(f"  {'loop and the rest':36s} {rest:7.3f} s  {100 * rest / total:5.1f}%")

if __name__ == "__main__":
    main()
