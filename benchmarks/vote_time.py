"""What a belief's vote costs: the plain vote and the vote by nearness of robots' forests, over
every cell's look of their map, on checkpoints of experiment trials.

    .venv/bin/python benchmarks/vote_time.py runs/experiment/trials/*/robot1.ckpt [--radius 0.05]

Per checkpoint (a trial folder's name begins with its map): the least of 7 wall times of
``predict_proba_many`` over the 6,400 cells, with ``vote_radius`` 0 and with ``--radius``
(which weighs by nearness only if an adopted tree votes: else the two are the same vote), and
a digest of the probabilities by nearness (to compare two versions of the code).
"""

from __future__ import annotations

import argparse
import hashlib
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from swarm.agent import kernels  # noqa: E402
from swarm.agent.checkpoint import load  # noqa: E402
from swarm.agent.forest import EvolutionaryForest  # noqa: E402
from swarm.world.maps import load_map  # noqa: E402
from swarm.world.world import World  # noqa: E402

REPEATS = 7


def least_time(forest: EvolutionaryForest, looks: np.ndarray) -> float:
    """The least wall time of ``REPEATS`` votes of ``forest`` over ``looks``."""
    times = []
    for _ in range(REPEATS):
        start = time.perf_counter()
        forest.predict_proba_many(looks)
        times.append(time.perf_counter() - start)
    return min(times)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__,
                                     formatter_class=argparse.RawTextHelpFormatter)
    parser.add_argument("checkpoints", nargs="+", type=Path)
    parser.add_argument("--radius", type=float, default=0.05)
    args = parser.parse_args()
    kernels.warm()
    print("| checkpoint | plain vote, ms | by nearness, ms | ratio | digest |")
    print("|---|---|---|---|---|")
    for path in args.checkpoints:
        world_map = load_map(path.parent.name.split("-")[0])
        rows, cols = world_map.shape
        cells = np.stack(np.meshgrid(np.arange(rows), np.arange(cols), indexing="ij"),
                         axis=-1).reshape(-1, 2)
        looks = World(world_map, start=0, seed=1).features(cells)
        forest = EvolutionaryForest.from_state(load(path)["forest"])
        seconds = []
        for radius in (0.0, args.radius):
            forest.vote_radius = radius
            proba = forest.predict_proba_many(looks)
            seconds.append(least_time(forest, looks))
        digest = hashlib.sha1(proba.tobytes()).hexdigest()[:12]
        plain, near = (1000 * s for s in seconds)
        print(f"| {path.parent.name}/{path.name} | {plain:.2f} | {near:.2f} | "
              f"{near / plain:.1f} | {digest} |")


if __name__ == "__main__":
    main()
