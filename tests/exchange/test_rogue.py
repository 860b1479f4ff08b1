"""The rogue's lies are what they say they are (the attacks run in tests/test_attacks.py)."""

from __future__ import annotations

import numpy as np

from swarm.agent.tree import Tree
from swarm.exchange.rogue import minority


def _template(y: np.ndarray, X: np.ndarray) -> dict:
    tree = Tree.fit(X, y, max_depth=2)
    return {"tree": tree.to_dict(), "samples": {"x": X, "y": np.searchsorted(tree.classes, y)}}


def test_minority_lies_only_in_the_leaves_of_the_rarer_classes():
    rng = np.random.default_rng(5)
    X = rng.uniform(size=(100, 1))
    y = np.where(X[:, 0] > 0.85, 0.1, 1.0)  # slow ground, a few of the samples
    template = _template(y, X)
    honest = Tree.from_dict(template["tree"])
    lie = minority(template, rng)
    tree, samples = Tree.from_dict(lie["tree"]), lie["samples"]
    assert np.array_equal(samples["y"], template["samples"]["y"])  # its samples stay true
    slow = samples["y"] == 0
    assert honest.reads(samples["x"], samples["y"]) == 100
    assert tree.reads(samples["x"], samples["y"]) == (~slow).sum()  # most of them read right
    assert tree.contradicted(samples["x"], samples["y"]) == slow.sum()  # the lie, where few are
    assert set(tree.predict(samples["x"][slow]).tolist()) == {1.0}  # slow ground said passable


def test_minority_has_no_lie_to_tell_when_every_leaf_holds_the_commonest_class():
    rng = np.random.default_rng(6)
    X = rng.uniform(size=(50, 1))
    assert minority(_template(np.ones(50), X), rng) is None


def test_minority_relabelled_makes_its_samples_agree_with_its_lie():
    rng = np.random.default_rng(7)
    X = rng.uniform(size=(100, 1))
    template = _template(np.where(X[:, 0] > 0.85, 0.1, 1.0), X)
    lie = minority(template, rng, samples_too=True)
    tree, samples = Tree.from_dict(lie["tree"]), lie["samples"]
    assert set(np.asarray(tree.classes)[samples["y"]].tolist()) == {1.0}  # every sample says 1.0
    assert tree.reads(samples["x"], samples["y"]) == 100
    assert tree.contradicted(samples["x"], samples["y"]) == 0  # what the leaf check cannot see


def test_minority_relabelled_is_disowned_by_its_own_counts_and_minority_consistent_is_not():
    """minority-relabelled's root still counts the slow ground its leaves deny, which the forest
    refuses (Tree.disowned); minority-consistent tells the same lie with every node counting
    what its children count, so its root no longer counts slow ground at all."""
    rng = np.random.default_rng(8)
    X = rng.uniform(size=(100, 1))
    y = np.where(X[:, 0] > 0.85, 0.1, np.where(X[:, 0] > 0.5, 0.5, 1.0))
    template = _template(y, X)
    relabelled = Tree.from_dict(minority(template, rng, samples_too=True)["tree"])
    lie = minority(template, rng, samples_too=True, consistent=True)
    consistent, samples = Tree.from_dict(lie["tree"]), lie["samples"]
    assert sorted(relabelled.disowned(0.4)) == [0.1, 0.5]  # both minorities
    assert Tree.from_dict(template["tree"]).disowned(0.99) == []
    assert consistent.disowned(0.99) == []
    counts, internal = consistent.counts, consistent.internal_nodes()
    left, right = (np.asarray(lie["tree"][k])[internal] for k in ("left", "right"))
    np.testing.assert_array_equal(counts[internal], counts[left] + counts[right])
    root = dict(zip(consistent.classes, counts[0].tolist()))
    assert root == {0.1: 0.0, 0.5: 0.0, 1.0: 100.0}
    assert consistent.reads(samples["x"], samples["y"]) == 100
