"""Fingerprints of what the forest learns: run at two commits and diff, to show a change of how the
forest computes left what it learns bit for bit the same.

    .venv/bin/python benchmarks/forest_identity.py > after.txt
    .venv/bin/python OTHER_CHECKOUT/benchmarks/forest_identity.py > before.txt
    diff before.txt after.txt

It fingerprints the ``swarm`` of the tree it sits in (not the installed one), so that the same
command in two checkouts compares them.

Each line is a scenario, a checkpoint and a hash of the forest's state (``state_dict`` but the
hyperparameters, which the scenario fixes: trees slot for slot, reservoirs, fitness, generator
state) with its probabilities over 6,400 rows:
batches of 1 to 100 rows, a dict stream whose fourth feature emerges, adoption of another forest's
trees with their samples, a checkpoint round trip, a class that comes late, under the default,
the robot's and two small parameter sets; then long batch and dict streams; then ``Tree.fit`` and
``Tree.grow`` on random data.
"""

from __future__ import annotations

import hashlib
import pickle
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from swarm.agent.forest import EvolutionaryForest  # noqa: E402
from swarm.agent.tree import Tree  # noqa: E402
from swarm.config import ROBOT_FOREST  # noqa: E402


def canon(o):
    """Plain data in one order (numpy arrays as dtype, shape and bytes)."""
    if isinstance(o, dict):
        return tuple((k, canon(v)) for k, v in sorted(o.items(), key=lambda kv: str(kv[0])))
    if isinstance(o, list | tuple):
        return tuple(canon(v) for v in o)
    if isinstance(o, np.ndarray):
        return (str(o.dtype), o.shape, o.tobytes())
    if isinstance(o, np.generic):
        return o.item()
    return o


def fingerprint(forest: EvolutionaryForest, X: np.ndarray) -> str:
    """Of what the forest learned and predicts (its hyperparameters, which each scenario fixes,
    left out: a new one at its default changes no fingerprint)."""
    p = forest.predict_proba_many(X)
    state = {k: v for k, v in forest.state_dict().items() if k != "params"}
    return hashlib.sha1(pickle.dumps((canon(state), p.tobytes()))).hexdigest()[:12]


def stream(seed: int, n: int, d: int = 4, n_classes: int = 4):
    rng = np.random.default_rng(seed)
    X = rng.uniform(-1, 1, (n, d))
    y = (X[:, 0] + 0.5 * X[:, 1] > 0).astype(int) + (X[:, 2] > 0.3) + (X[:, 3] > 0.7)
    y = np.minimum(y, n_classes - 1)
    flip = rng.random(n) < 0.1
    y[flip] = rng.integers(0, n_classes, flip.sum())
    return X, y


def scenarios(name: str, params: dict, X_test: np.ndarray):
    X, y = stream(1, 3000)
    f = EvolutionaryForest(seed=3, **params)
    start, q, sizes = 0, 0, [1, 3, 32, 64, 100, 7, 2]
    while start < len(y):
        b = sizes[q % len(sizes)]
        q += 1
        f.learn_many(X[start : start + b], y[start : start + b])
        start += b
        if q % 25 == 0:
            yield name, "batches", start, fingerprint(f, X_test)
    g = EvolutionaryForest(seed=4, **params)
    for i in range(1500):  # the fourth feature emerges at sample 301
        g.learn_one({str(j): float(X[i, j]) for j in range(4 if i > 300 else 3)}, int(y[i]))
        if i % 300 == 299:
            yield name, "learn_one", i + 1, fingerprint(g, X_test)
    for m in f.fittest(3):
        g.adopt(m.tree.to_dict(), "peer", m.samples)  # judged on its evidence, not its fitness
    yield name, "adopted", 3, fingerprint(g, X_test)
    restored = EvolutionaryForest.from_state(g.state_dict())
    for forest, tag in ((g, "learning on"), (restored, "restored, learning on")):
        forest.learn_many(X[1500:2500], y[1500:2500])
        yield name, tag, 1000, fingerprint(forest, X_test)
    restored.learn_many(np.tile([[5.0, 5, 5, 5]], (40, 1)), np.full(40, 9))
    yield name, "a class comes late", 40, fingerprint(restored, X_test)


def long_streams():
    X, y = stream(7, 20000, d=10, n_classes=2)
    X_test = np.random.default_rng(5).uniform(-1, 1, (500, 10))
    f = EvolutionaryForest(seed=0)
    for s in range(0, 20000, 32):
        f.learn_many(X[s : s + 32], y[s : s + 32])
    yield "long", "learn_many(32)", 20000, fingerprint(f, X_test)
    f = EvolutionaryForest(seed=0)
    for i in range(4000):
        f.learn_one({f"f{j}": float(X[i, j]) for j in range(10)}, int(y[i]))
    yield "long", "learn_one", 4000, fingerprint(f, X_test)


def trees():
    rng = np.random.default_rng(0)
    for trial in range(30):
        n, d, c = int(rng.integers(2, 400)), int(rng.integers(1, 6)), int(rng.integers(1, 6))
        X = np.round(rng.normal(size=(n, d)), int(rng.integers(0, 3)))
        y = rng.integers(0, c, n)
        fitted = Tree.fit(X, y, max_depth=[None, 3, 8][trial % 3],
                          max_nodes=[None, 7, 31][trial % 3 - 1], min_samples_leaf=1 + trial % 3)
        grown = Tree([str(j) for j in range(d)])
        for _ in range(10):
            grown.grow(X, y, max_depth=5, min_samples_leaf=2)
        state = (canon(fitted.state()), canon(grown.state()), fitted.predict_proba(X).tobytes())
        yield "tree", "fit and grow", trial, hashlib.sha1(pickle.dumps(state)).hexdigest()[:12]


def main() -> None:
    X_test = stream(99, 6400)[0]
    robot = dict(ROBOT_FOREST)
    sets = [("default", {}), ("robot", robot),
            ("small", {"n_trees": 6, "k": 2, "reservoir_size": 64, "max_nodes": 15}),
            ("unit test 2", EvolutionaryForest._unit_test_params()[2])]
    for name, params in sets:
        for row in scenarios(name, params, X_test):
            print(*row, flush=True)
    for row in (*long_streams(), *trees()):
        print(*row, flush=True)


if __name__ == "__main__":
    main()
