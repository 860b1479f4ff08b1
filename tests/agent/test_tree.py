"""Tree: entropy dichotomization checked by hand, grow/prune, plain-data form, bad input."""

from __future__ import annotations

import math

import numpy as np
import pytest

from swarm.agent.builder import entropy, information_gain, node_gains
from swarm.agent.tree import Tree, TreeFormatError


def _h(*p: float) -> float:
    return -sum(q * math.log2(q) for q in p if q > 0)


def test_entropy_and_gain_by_hand():
    assert entropy(np.array([2.0, 2.0])) == pytest.approx(1.0)
    assert entropy(np.array([4.0, 0.0])) == pytest.approx(0.0)
    assert entropy(np.array([1.0, 3.0])) == pytest.approx(_h(0.25, 0.75))
    # S = 3 a + 3 b, split into (3a, 1b) and (0a, 2b)
    gain = information_gain(np.array([3.0, 3.0]), np.array([3.0, 1.0]), np.array([0.0, 2.0]))
    assert gain == pytest.approx(1.0 - 4 / 6 * _h(0.75, 0.25) - 2 / 6 * 0.0)


def test_chosen_split_by_hand():
    # feature 0 separates perfectly between 2 and 3; feature 1 is worse.
    X = np.array([[0, 5], [1, 1], [2, 5], [3, 1], [4, 5], [5, 1]], dtype=float)
    y = ["a", "a", "a", "b", "b", "b"]
    tree = Tree.fit(X, y, max_depth=1)
    assert tree.feature[0] == 0
    assert tree.threshold[0] == pytest.approx(2.5)
    assert tree.counts[0].tolist() == [3.0, 3.0]
    assert tree.predict(X).tolist() == y
    # feature 1 alone: the best threshold is 3.0 (1 | 5), gain 1 - 2 * (1/2) H(1/3, 2/3)
    t1 = Tree.fit(X[:, [1]], y, max_depth=1)
    assert t1.threshold[0] == pytest.approx(3.0)
    gains = node_gains(t1)
    assert gains[0] == pytest.approx(1.0 - _h(1 / 3, 2 / 3))


def test_grow_picks_leaf_with_highest_weighted_gain_and_prune_least():
    X = np.array([[0.0], [1.0], [2.0], [3.0], [10.0], [11.0], [12.0], [13.0]])
    y = [0, 1, 0, 1, 2, 2, 2, 2]
    tree = Tree(["0"], [0, 1, 2])
    tree.update(X, np.array(y))
    assert tree.grow(X, y)  # splits 0..3 from 10..13: the largest entropy decrease
    assert tree.feature[0] == 0 and 3.0 < tree.threshold[0] < 10.0
    assert tree.n_nodes == 3
    assert tree.grow(X, y)  # then the mixed left leaf
    assert tree.n_nodes == 5
    before = tree.to_dict()
    assert tree.prune()  # the only twig: the left split
    assert tree.n_nodes == 3
    d = tree.to_dict()
    assert d["feature"].shape == (3,)  # the orphans are compacted away
    assert d["threshold"][0] == before["threshold"][0]


def test_fit_reaches_purity_and_respects_limits():
    rng = np.random.default_rng(1)
    X = rng.normal(size=(500, 4))
    y = (X[:, 0] * X[:, 1] > 0).astype(int)
    full = Tree.fit(X, y)
    assert (full.predict(X) == y).all()
    shallow = Tree.fit(X, y, max_depth=3)
    assert shallow.depth <= 3
    small = Tree.fit(X, y, max_nodes=9)
    assert small.n_nodes <= 9


def test_predict_proba_columns_follow_classes():
    X = np.array([[0.0], [1.0], [2.0], [3.0]])
    tree = Tree.fit(X, [0.5, 0.5, 1.0, 1.0])
    assert tree.classes == [0.5, 1.0]
    p = tree.predict_proba(np.array([[0.0], [3.0]]))
    assert p.tolist() == [[1.0, 0.0], [0.0, 1.0]]


def test_reads_counts_the_samples_its_leaves_label_as_theirs():
    rng = np.random.default_rng(3)
    X = rng.uniform(size=(200, 2))
    y = (X[:, 0] > 0.5).astype(int)
    tree = Tree.fit(X, y, max_depth=1)
    assert tree.reads(X, y) == 200
    assert tree.reads(X, 1 - y) == 0  # true samples, lying leaves: what the vouching checks
    assert tree.reads(X[:10], np.where(np.arange(10) < 3, 1 - y[:10], y[:10])) == 7
    assert Tree(["a", "b"], [0, 1]).reads(X[:5], y[:5]) == 0  # no counts: nothing is read


def test_contradicted_counts_the_samples_in_leaves_whose_counts_say_otherwise():
    rng = np.random.default_rng(4)
    X = rng.uniform(size=(200, 1))
    y = (X[:, 0] > 0.8).astype(int)  # a fifth of the samples of class 1, in the right leaf
    tree = Tree.fit(X, y, max_depth=1)
    assert tree.contradicted(X, y) == 0
    d = tree.to_dict()
    leaf_of_1 = int(tree.apply(X[y == 1][:1])[0])
    d["counts"][leaf_of_1] = [5.0, 0.0]  # that leaf lies: it counts class 0 only
    liar = Tree.from_dict(d)
    assert liar.reads(X, y) == (y == 0).sum()  # it still reads four in five right
    assert liar.contradicted(X, y) == (y == 1).sum()  # and contradicts every sample of class 1
    # a tie in a leaf is no contradiction; an empty tree contradicts nothing
    assert tree.contradicted(X[y == 1][:1].repeat(2, 0), [0, 1]) == 0
    assert Tree(["a"], [0, 1]).contradicted(X[:5], y[:5]) == 0


def test_empty_tree_defined_answers():
    tree = Tree(["a", "b"])
    assert tree.predict(np.zeros((3, 2))).tolist() == [None, None, None]
    assert tree.predict_proba(np.zeros((3, 2))).shape == (3, 0)
    t2 = Tree(["a"], [0, 1])
    assert t2.predict_proba(np.zeros((1, 1))).tolist() == [[0.5, 0.5]]


def test_round_trip_schema():
    rng = np.random.default_rng(2)
    X = rng.normal(size=(300, 3))
    y = np.where(X[:, 0] > 0, "pass", "block")
    tree = Tree.fit(X, y, max_depth=5)
    d = tree.to_dict()
    assert d["feature"].dtype == np.int32 and d["left"].dtype == np.int32
    assert d["threshold"].dtype == np.float64 and d["counts"].dtype == np.float64
    internal = d["left"] >= 0
    assert (d["left"][internal] > np.flatnonzero(internal)).all()
    again = Tree.from_dict(d)
    np.testing.assert_array_equal(again.predict(X), tree.predict(X))
    np.testing.assert_array_equal(again.predict_proba(X), tree.predict_proba(X))


@pytest.mark.parametrize(
    "mutate",
    [
        lambda d: d.pop("left"),
        lambda d: d.__setitem__("left", d["left"][:-1]),
        lambda d: d["left"].__setitem__(0, 0),  # a cycle
        lambda d: d["right"].__setitem__(0, d["left"][0]),
        lambda d: d["threshold"].__setitem__(0, np.nan),
        lambda d: d["counts"].__setitem__((0, 0), -1.0),
        lambda d: d["feature"].__setitem__(0, 99),
        lambda d: d.__setitem__("features", [1, 2, 3]),
        lambda d: d.__setitem__("classes", [[1], [2]]),
        lambda d: d.__setitem__("feature", np.array(["x"] * len(d["feature"]))),
        lambda d: d.__setitem__("counts", d["counts"][:, :1]),
    ],
)
def test_from_dict_rejects_malformed(mutate):
    X = np.array([[0.0, 1.0], [1.0, 0.0], [2.0, 1.0], [3.0, 0.0]])
    d = Tree.fit(X, [0, 0, 1, 1]).to_dict()
    mutate(d)
    with pytest.raises(TreeFormatError):
        Tree.from_dict(d)


def test_from_dict_rejects_non_dict():
    with pytest.raises(TreeFormatError):
        Tree.from_dict([1, 2])
    assert issubclass(TreeFormatError, ValueError)


def test_bad_input():
    tree = Tree.fit(np.array([[0.0], [1.0]]), [0, 1])
    with pytest.raises(ValueError, match="finite"):
        tree.predict(np.array([[np.nan]]))
    with pytest.raises(ValueError, match="columns"):
        tree.predict(np.zeros((2, 3)))
    with pytest.raises(ValueError, match="finite"):
        Tree.fit(np.array([[np.inf], [1.0]]), [0, 1])
    with pytest.raises(ValueError, match="labels"):
        Tree.fit(np.array([[0.0], [1.0]]), [[0], [1]])
    with pytest.raises(ValueError):
        Tree.fit(np.zeros((3, 1)), [0, 1])


def test_split_after_compaction_splits_the_chosen_leaf():
    # prune a grown tree to its root (orphaned slots stay), then grow until a split has to
    # compact the arrays first: the split must land on the leaf that was chosen
    rng = np.random.default_rng(3)
    X = rng.normal(size=(400, 2))
    y = np.digitize(X[:, 0] + 0.5 * X[:, 1], np.linspace(-2, 2, 12))
    tree = Tree.fit(X, y, max_nodes=31)
    while tree.prune():
        pass
    assert tree.n_nodes == 1
    grown = 0
    while tree.grow(X, y, min_samples_leaf=2) and grown < 40:
        grown += 1
        d = tree.to_dict()
        assert d["feature"].shape == (tree.n_nodes,)  # every counted node is reachable
        Tree.from_dict(d)
    assert grown > 15
    assert tree.renumberings >= 1
