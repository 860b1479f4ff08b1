"""Conformance checks every learner of swarm.agent passes (in the spirit of river's ``checks``).

``check_learner(factory)`` takes a function ``factory(seed) -> model`` of a batch learner with
``learn_many(X, y)``, ``predict_many(X)``, ``predict_proba_many(X)`` and a plain-data round trip
(``to_dict``/``from_dict`` or ``state_dict``/``from_state``), and asserts the contract.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import numpy as np

__all__ = ["check_learner", "round_trip"]


def _stream(seed: int, n: int = 300) -> tuple[np.ndarray, np.ndarray]:
    rng = np.random.default_rng(seed)
    X = rng.uniform(-1, 1, size=(n, 3))
    y = np.where(X[:, 0] + 0.5 * X[:, 1] > 0, 1, 0) + np.where(X[:, 2] > 0.6, 1, 0)
    return X, y


def round_trip(model: Any) -> Any:
    """The model rebuilt from its plain-data form."""
    if hasattr(model, "to_dict"):
        return type(model).from_dict(model.to_dict())
    return type(model).from_state(model.state_dict())


def check_learner(factory: Callable[[int], Any]) -> None:
    """Assert the learner contract; ``factory(seed)`` returns a fresh (untrained) model."""
    X, y = _stream(0)
    X_test, _ = _stream(1, 100)

    # empty model: a defined answer, not an exception
    empty = factory(0)
    p = empty.predict_proba_many(X_test)
    assert p.shape[0] == X_test.shape[0]
    assert len(empty.predict_many(X_test)) == X_test.shape[0]

    # same seed -> same predictions
    a, b = factory(3).learn_many(X, y), factory(3).learn_many(X, y)
    np.testing.assert_array_equal(a.predict_many(X_test), b.predict_many(X_test))
    np.testing.assert_array_equal(a.predict_proba_many(X_test), b.predict_proba_many(X_test))

    # it learns something
    assert (a.predict_many(X) == y).mean() > 0.7

    # probabilities are distributions over the classes seen
    p = a.predict_proba_many(X_test)
    assert p.shape == (X_test.shape[0], 3)
    np.testing.assert_allclose(p.sum(axis=1), 1.0)
    assert (p >= 0).all()

    # plain-data round trip gives identical predictions
    c = round_trip(a)
    np.testing.assert_array_equal(c.predict_many(X_test), a.predict_many(X_test))
    np.testing.assert_array_equal(c.predict_proba_many(X_test), a.predict_proba_many(X_test))

    # an unseen class arrives later: it becomes predictable, old classes stay
    d = factory(4).learn_many(X, y)
    X_new = np.tile([[5.0, 5.0, 5.0]], (60, 1))
    d.learn_many(X_new, np.full(60, 7))
    p = d.predict_proba_many(X_test)
    assert p.shape[1] == 4
    assert set(np.unique(d.predict_many(np.vstack([X, X_new])))) >= {7}
