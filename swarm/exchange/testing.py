"""Valid random trees and offers in the codec's plain-data form, for tests and benchmarks.

>>> import numpy as np
>>> tree = random_tree(np.random.default_rng(0), n_nodes=7)
>>> len(tree["feature"]), int((tree["feature"] == -1).sum())
(7, 4)
"""

from __future__ import annotations

from typing import Any

import numpy as np


def random_tree(
    rng: np.random.Generator, n_nodes: int = 101, n_features: int = 8, n_classes: int = 4
) -> dict[str, Any]:
    """A valid tree of ``n_nodes`` (odd) nodes grown by splitting random leaves."""
    if n_nodes < 1 or n_nodes % 2 == 0:
        raise ValueError("a binary tree with both children everywhere has an odd node count")
    left = [-1]
    right = [-1]
    leaves = [0]
    while len(left) < n_nodes:
        node = leaves.pop(int(rng.integers(len(leaves))))
        left[node], right[node] = len(left), len(left) + 1
        leaves += [len(left), len(left) + 1]
        left += [-1, -1]
        right += [-1, -1]
    left_a = np.array(left, dtype=np.int32)
    feature = np.where(left_a == -1, -1, rng.integers(0, n_features, n_nodes)).astype(np.int32)
    return {
        "features": [f"f{i}" for i in range(n_features)],
        "classes": list(range(n_classes)),
        "feature": feature,
        "threshold": rng.normal(size=n_nodes),
        "left": left_a,
        "right": np.array(right, dtype=np.int32),
        "counts": rng.integers(0, 20, (n_nodes, n_classes)).astype(np.float64),
    }


def random_samples(rng: np.random.Generator, tree: dict[str, Any], n: int) -> dict[str, Any]:
    """``n`` random training samples ``{"x", "y"}`` for ``tree`` (its features, its classes)."""
    return {
        "x": rng.normal(size=(n, len(tree["features"]))).astype(np.float32),
        "y": rng.integers(0, len(tree["classes"]), n),
    }


def random_offers(
    rng: np.random.Generator,
    n_trees: int = 20,
    n_nodes: int = 101,
    origin: str = "r0",
    n_samples: int | None = None,
) -> list[dict[str, Any]]:
    """``n_trees`` tree offers as the agent publishes them, with ``n_samples`` samples each
    (None: without samples)."""
    offers = []
    for _ in range(n_trees):
        tree = random_tree(rng, n_nodes)
        samples = None if n_samples is None else random_samples(rng, tree, n_samples)
        offers.append(
            {
                "tree": tree,
                "fitness": float(rng.random()),
                "origin": origin,
                "age": int(rng.integers(0, 100)),
                "samples": samples,
            }
        )
    return offers
