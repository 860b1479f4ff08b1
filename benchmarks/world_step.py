"""Speed of `World.step` beside bare `mujoco.mj_step` on the same model, same physics steps.

Run: .venv/bin/python benchmarks/world_step.py [--map bands] [--seconds 60]
"""

from __future__ import annotations

import argparse
import time

import mujoco
import numpy as np

from swarm.world.maps import load_map
from swarm.world.world import World


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--map", default="bands")
    parser.add_argument("--seconds", type=float, default=60.0, help="sim seconds per measurement")
    parser.add_argument("--repeats", type=int, default=3)
    args = parser.parse_args()

    world = World(load_map(args.map), start=3, seed=0)
    n_periods = int(round(args.seconds / world.control_period))
    k = world._nstep
    commands = np.column_stack(
        [
            0.8 + 0.2 * np.sin(np.arange(n_periods) / 20),
            0.8 - 0.2 * np.sin(np.arange(n_periods) / 13),
        ]
    )

    def run_world() -> float:
        world.reset()
        t = time.perf_counter()
        for c in commands:
            world.step(c)
        return time.perf_counter() - t

    def run_bare() -> float:
        world.reset()
        model, data = world.model, world.data
        t = time.perf_counter()
        for c in commands:
            data.ctrl[:] = c / world.wheel_radius
            mujoco.mj_step(model, data, nstep=k)
        return time.perf_counter() - t

    bare, wrapped = [], []
    for _ in range(args.repeats):  # interleaved, best of: the machine is shared
        bare.append(run_bare())
        wrapped.append(run_world())
    steps = n_periods * k
    sim = n_periods * world.control_period
    b, w = min(bare), min(wrapped)
    print(f"map {args.map}: {n_periods} control periods x {k} physics steps ({sim:.0f} s sim)")
    print(f"bare mj_step : {steps / b:9.0f} steps/s  {sim / b:7.1f}x real time")
    print(
        f"World.step   : {steps / w:9.0f} steps/s  {sim / w:7.1f}x real time"
        f"  ({n_periods / w:.0f} control periods/s)"
    )
    print(f"World keeps {100 * b / w:.1f}% of bare physics speed (target >= 80%)")


if __name__ == "__main__":
    main()
