"""The tree and the forest pass the same learner conformance checks, one test id per check."""

from __future__ import annotations

import numpy as np
import pytest

from swarm.agent.checks import yield_checks
from swarm.agent.forest import EvolutionaryForest
from swarm.agent.tree import Tree


class FittedTree:
    """A batch learner around ``Tree.fit`` (refits on everything seen) for the checks."""

    def __init__(self, seed: int = 0, tree: Tree | None = None):
        self.seed = seed
        self.tree = tree
        self._X: list[np.ndarray] = []
        self._y: list[np.ndarray] = []

    def learn_many(self, X, y):
        self._X.append(np.asarray(X, float))
        self._y.append(np.asarray(y))
        self.tree = Tree.fit(np.vstack(self._X), np.concatenate(self._y), max_depth=8)
        return self

    def predict_many(self, X):
        X = np.asarray(X, float)
        return self.tree.predict(X) if self.tree else np.full(len(X), None)

    def predict_proba_many(self, X):
        X = np.asarray(X, float)
        return self.tree.predict_proba(X) if self.tree else np.zeros((len(X), 0))

    def to_dict(self):
        return self.tree.to_dict()

    @classmethod
    def from_dict(cls, d):
        return cls(tree=Tree.from_dict(d))


def _learners():
    yield "tree", FittedTree
    for q, params in enumerate(EvolutionaryForest._unit_test_params()):
        yield f"forest{q}", lambda seed, params=params: EvolutionaryForest(seed=seed, **params)


CASES = [pytest.param(factory, check, id=f"{name}:{check.__name__}")
         for name, factory in _learners() for check in yield_checks(factory)]


@pytest.mark.parametrize("factory, check", CASES)
def test_learner_conformance(factory, check):
    check(factory)
