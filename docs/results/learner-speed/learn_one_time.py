"""predict_one + learn_one, microseconds of CPU per sample: 12 reps of 3,000 samples of a noisy
linear stream, the forest as benchmarks/forest_vs_river.py runs it (every tree voting, one
sample a side). It takes the swarm of the folder it is run from, so alternate two checkouts to
compare them on a machine whose speed drifts (the first rep includes loading the kernels):

    for i in 1 2 3 4; do
        (cd A && python PATH/learn_one_time.py); (cd B && python PATH/learn_one_time.py)
    done
"""

import sys
import time

import numpy as np

sys.path.insert(0, ".")
from swarm.agent.forest import EvolutionaryForest  # noqa: E402

rng = np.random.default_rng(0)
X = rng.uniform(0, 10, size=(3000, 3))
y = ((X[:, 0] + X[:, 1]) > 10).astype(int)
flip = rng.random(3000) < 0.1
y[flip] = 1 - y[flip]
rows = [{"a": float(r[0]), "b": float(r[1]), "c": float(r[2])} for r in X]
per_sample = []
for rep in range(12):
    forest = EvolutionaryForest(seed=rep, n_voters=20, min_samples_leaf=1)
    start = time.process_time()
    for x, label in zip(rows, y.tolist(), strict=True):
        forest.predict_one(x)
        forest.learn_one(x, label)
    per_sample.append((time.process_time() - start) / len(rows) * 1e6)
print(" ".join(f"{t:.1f}" for t in per_sample), "us per sample (predict+learn)")
