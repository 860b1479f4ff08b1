"""Conformance checks every learner of swarm.agent passes, as small named checks (in the manner of
river's ``utils.estimator_checks``).

``yield_checks(factory)`` yields functions ``check(factory)``; ``factory(seed)`` returns a fresh
(untrained) batch learner with ``learn_many(X, y)``, ``predict_many(X)``,
``predict_proba_many(X)`` and a plain-data round trip (``to_dict``/``from_dict`` or
``state_dict``/``from_state``). Learners with a dict interface (``learn_one(x: dict, y)``,
``predict_one``, ``predict_proba_one``) also get the checks of dict streams: features that emerge
later, features that disappear, and the order of the keys. A learner class may offer
``_unit_test_params()``: keyword sets for small, fast instances to check.
"""

from __future__ import annotations

from collections.abc import Callable, Iterator
from typing import Any

import numpy as np

__all__ = ["round_trip", "yield_checks"]

Factory = Callable[[int], Any]


def _stream(seed: int, n: int = 300) -> tuple[np.ndarray, np.ndarray]:
    rng = np.random.default_rng(seed)
    X = rng.uniform(-1, 1, size=(n, 3))
    y = np.where(X[:, 0] + 0.5 * X[:, 1] > 0, 1, 0) + np.where(X[:, 2] > 0.6, 1, 0)
    return X, y


def _rows(X: np.ndarray, names: list[str]) -> list[dict[str, float]]:
    return [dict(zip(names, map(float, row), strict=True)) for row in X]


def round_trip(model: Any) -> Any:
    """The model rebuilt from its plain-data form."""
    if hasattr(model, "to_dict"):
        return type(model).from_dict(model.to_dict())
    return type(model).from_state(model.state_dict())


def check_empty_model_answers(factory: Factory) -> None:
    """Before any learning: a defined answer for every row, not an exception."""
    X, _ = _stream(1, 100)
    empty = factory(0)
    assert empty.predict_proba_many(X).shape[0] == X.shape[0]
    assert len(empty.predict_many(X)) == X.shape[0]


def check_same_seed_same_predictions(factory: Factory) -> None:
    X, y = _stream(0)
    X_test, _ = _stream(1, 100)
    a, b = factory(3).learn_many(X, y), factory(3).learn_many(X, y)
    np.testing.assert_array_equal(a.predict_many(X_test), b.predict_many(X_test))
    np.testing.assert_array_equal(a.predict_proba_many(X_test), b.predict_proba_many(X_test))


def check_learns_something(factory: Factory) -> None:
    X, y = _stream(0)
    assert (factory(3).learn_many(X, y).predict_many(X) == y).mean() > 0.7


def check_probabilities_are_distributions(factory: Factory) -> None:
    """Over the classes seen, rows summing to 1."""
    X, y = _stream(0)
    X_test, _ = _stream(1, 100)
    p = factory(3).learn_many(X, y).predict_proba_many(X_test)
    assert p.shape == (X_test.shape[0], 3)
    np.testing.assert_allclose(p.sum(axis=1), 1.0)
    assert (p >= 0).all()


def check_round_trip_predicts_the_same(factory: Factory) -> None:
    X, y = _stream(0)
    X_test, _ = _stream(1, 100)
    a = factory(3).learn_many(X, y)
    c = round_trip(a)
    np.testing.assert_array_equal(c.predict_many(X_test), a.predict_many(X_test))
    np.testing.assert_array_equal(c.predict_proba_many(X_test), a.predict_proba_many(X_test))


def check_unseen_class_arrives_later(factory: Factory) -> None:
    """A class that appears late becomes predictable; the old classes stay."""
    X, y = _stream(0)
    X_test, _ = _stream(1, 100)
    d = factory(4).learn_many(X, y)
    X_new = np.tile([[5.0, 5.0, 5.0]], (60, 1))
    d.learn_many(X_new, np.full(60, 7))
    assert d.predict_proba_many(X_test).shape[1] == 4
    assert set(np.unique(d.predict_many(np.vstack([X, X_new])))) >= {7}


def check_emerging_features(factory: Factory) -> None:
    """A dict stream whose useful feature appears only halfway: the learner takes it up."""
    X, y = _stream(0, 600)
    model = factory(5)
    for row, label in zip(_rows(X[:300, 1:], ["b", "c"]), y[:300], strict=True):
        model.learn_one(row, int(label))
    for row, label in zip(_rows(X[300:], ["a", "b", "c"]), y[300:], strict=True):
        model.learn_one(row, int(label))
    X_test, y_test = _stream(1, 200)
    hits = [model.predict_one(r) == t for r, t in zip(_rows(X_test, ["a", "b", "c"]), y_test,
                                                        strict=True)]
    assert np.mean(hits) > 0.7


def check_disappearing_features(factory: Factory) -> None:
    """Features that stop coming: predictions go on, from what is left, as distributions."""
    X, y = _stream(0)
    model = factory(6)
    for row, label in zip(_rows(X, ["a", "b", "c"]), y, strict=True):
        model.learn_one(row, int(label))
    X_test, _ = _stream(1, 50)
    for row in _rows(X_test[:, :1], ["a"]):
        proba = model.predict_proba_one(row)
        assert set(proba) == {0, 1, 2}
        assert abs(sum(proba.values()) - 1.0) < 1e-9
        assert model.predict_one(row) in (0, 1, 2)


def check_key_order_does_not_matter(factory: Factory) -> None:
    """The same samples with their dict keys in another order: the same predictions."""
    X, y = _stream(0)
    X_test, _ = _stream(1, 60)
    names = ["a", "b", "c"]
    models = []
    for order in (names, names[::-1]):
        model = factory(7)
        for row, label in zip(_rows(X, names), y, strict=True):
            model.learn_one({k: row[k] for k in order}, int(label))
        models.append(model)
    for row in _rows(X_test, names):
        shuffled = {k: row[k] for k in names[::-1]}
        assert models[0].predict_proba_one(row) == models[1].predict_proba_one(shuffled)
        assert models[0].predict_proba_one(row) == models[0].predict_proba_one(shuffled)


_BATCH = (check_empty_model_answers, check_same_seed_same_predictions, check_learns_something,
          check_probabilities_are_distributions, check_round_trip_predicts_the_same,
          check_unseen_class_arrives_later)
_DICT = (check_emerging_features, check_disappearing_features, check_key_order_does_not_matter)


def yield_checks(factory: Factory) -> Iterator[Callable[[Factory], None]]:
    """The checks that apply to the learners ``factory`` makes."""
    yield from _BATCH
    if hasattr(factory(0), "learn_one"):
        yield from _DICT
