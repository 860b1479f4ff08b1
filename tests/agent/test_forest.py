"""EvolutionaryForest: the paper's six steps, exchange, checkpoints, bad input."""

from __future__ import annotations

import numpy as np
import pytest

from swarm.agent import kernels as K
from swarm.agent.forest import EvolutionaryForest, Member
from swarm.agent.reputation import Reputation
from swarm.agent.tree import Tree, TreeFormatError
from swarm.exchange.rogue import minority


def stream(seed: int, n: int, flip: bool = False):
    rng = np.random.default_rng(seed)
    X = rng.uniform(-1, 1, size=(n, 3))
    y = (X[:, 0] + 0.3 * X[:, 1] > 0).astype(int)
    return X, (1 - y if flip else y)


def tree_prediction(forest: EvolutionaryForest, i: int, x: np.ndarray):
    """What tree i predicts for one global-column row (None for an empty leaf)."""
    tree = forest._trees[i]
    if not tree.classes or not tree.features:
        return None
    cols = [forest._fidx[f] for f in tree.features]
    leaf = tree.apply(x[None, cols])[0]
    c = tree.counts[leaf]
    return tree.classes[int(c.argmax())] if c.sum() > 0 else None


def test_oob_fitness_update_by_hand():
    X, y = stream(0, 200)
    f = EvolutionaryForest(seed=1, n_trees=5, k=2, fitness_rate=0.1)
    f.learn_many(X[:150], y[:150])
    x, label = X[150], int(y[150])
    before = f._fitness.copy()
    n_before = f._res.n.copy()
    age_before = f._age.copy()
    preds = [tree_prediction(f, i, x) for i in range(5)]
    f.learn_one({str(j): float(v) for j, v in enumerate(x)}, label)
    inbag = f._res.n > n_before  # reservoirs are not full yet: the receivers grew
    assert inbag.sum() == 2
    assert (f._age == age_before + 1).all()
    a = 0.1
    for i in range(5):
        if inbag[i]:
            assert f._fitness[i] == before[i]  # in-bag: not scored
        else:
            expected = a * float(preds[i] == label) + (1 - a) * before[i]
            assert f._fitness[i] == pytest.approx(expected)


def test_each_sample_goes_to_k_trees():
    f = EvolutionaryForest(seed=2, n_trees=6, k=2, reservoir_size=100)
    X, y = stream(1, 30)
    f.learn_many(X, y)
    assert f._res.n.sum() == 30 * 2
    # the path counts of the roots count each sample once per receiving tree
    assert sum(t.counts[0].sum() for t in f._trees) == 30 * 2


def test_recombination_takes_the_union():
    f = EvolutionaryForest(
        seed=3, n_trees=4, k=1, reservoir_size=200, recombination_period=10**9, feature_fraction=0.4
    )
    rng = np.random.default_rng(0)
    X = rng.normal(size=(40, 5))
    y = rng.integers(0, 3, size=40)
    f.learn_many(X, y)
    f._fitness[:] = [0.9, 0.8, 0.3, 0.1]
    parents = [f._trees[0], f._trees[1]]
    res = [f._res.X[p, : f._res.n[p]].copy() for p in (0, 1)]
    f._recombine()
    child = f._trees[3]  # the weakest left, the child took its place
    assert f._origin[3] == "self" and f._age[3] == 0
    assert f._fitness[3] == pytest.approx(0.85)
    union_f = set(parents[0].features) | set(parents[1].features)
    assert set(child.features) == union_f
    assert set(child.classes) == set(parents[0].classes) | set(parents[1].classes)
    n = f._res.n[3]
    assert n == len(res[0]) + len(res[1])
    np.testing.assert_array_equal(f._res.X[3, :n], np.vstack(res))
    assert child.counts[0].sum() == n


def test_mutation_keeps_each_tree_within_budget():
    """Right after its mutation a tree is within its node budget; one whose fitness collapsed is
    pruned down to it."""
    f = EvolutionaryForest(seed=4, n_trees=8, k=3, max_nodes=31)
    X, y = stream(2, 1500)
    budgets = []
    for row, label in zip(X, y, strict=True):
        before = f._since_mut.copy()
        f.learn_many(row[None], [label])
        for i in np.flatnonzero(f._since_mut < before):  # mutated: its count started again
            budgets.append((f._trees[i].n_nodes, f._budget(float(f._fitness[i]))))
    assert budgets
    assert all(n <= b for n, b in budgets)
    assert max(n for n, _ in budgets) > 3  # trees did grow
    big = int(np.argmax([t.n_nodes for t in f._trees]))
    f._fitness[big] = 0.1
    f._since_mut[big] = f.mutation_period
    f.learn_many(X[:1], y[:1])
    assert f._trees[big].n_nodes <= f._budget(float(f._fitness[big])) < 9


def test_memory_is_bounded():
    f = EvolutionaryForest(seed=5, n_trees=6, k=2, reservoir_size=50, max_nodes=15)
    X, y = stream(3, 3000)
    f.learn_many(X, y)
    assert f._res.X.shape == (6, 50, 3)
    assert all(t._n <= 2 * 15 + 4 for t in f._trees)
    assert f._recent.X.shape[0] == f.buffer_size


def trained(seed: int, n: int, **kw) -> EvolutionaryForest:
    X, y = stream(seed, n)
    return EvolutionaryForest(seed=seed, **kw).learn_many(X, y)


def test_adopted_good_tree_survives_and_helps():
    sender = trained(10, 3000)
    good = sender.fittest(1)[0]
    assert isinstance(good, Member) and good.origin == "self"
    X_test, y_test = stream(99, 2000)
    receiver = trained(11, 12)
    without = (receiver.predict_many(X_test) == y_test).mean()
    assert receiver.adopt(good.tree, origin="robot-a")
    with_tree = (receiver.predict_many(X_test) == y_test).mean()
    assert with_tree > without + 0.05
    X, y = stream(12, 400)
    for x, label in zip(X, y, strict=True):
        receiver.learn_one({str(j): v for j, v in enumerate(x)}, int(label))
    assert "robot-a" in [s["origin"] for s in receiver.stats()]
    everyone = receiver.fittest(receiver.n_trees)
    assert [m.fitness for m in everyone] == sorted((m.fitness for m in everyone), reverse=True)
    own = [m for m in everyone if m.origin == "self"][:3]
    assert 0 < len(own) < receiver.n_trees      # it kept robot-a's tree, so some are not its own
    assert [(m.fitness, m.tree.to_dict()["threshold"].tolist()) for m in own] == [
        (m.fitness, m.tree.to_dict()["threshold"].tolist())
        for m in receiver.fittest(3, origin="self")]
    fitness, nodes, origins = receiver.population()   # the agent's cheap read of the same
    assert (fitness, nodes, origins) == tuple(
        [s[k] for s in receiver.stats()] for k in ("fitness", "nodes", "origin"))
    assert len(set(nodes)) > 1


def test_adopted_inverted_tree_dies_out():
    sender = trained(20, 3000)
    d = sender.fittest(1)[0].tree.to_dict()
    d["counts"] = d["counts"][:, ::-1].copy()  # the same tree with its labels swapped
    hostile = Tree.from_dict(d)
    # with recent samples to score it, it is refused at the door
    receiver = trained(21, 300)
    assert receiver.offer(hostile, origin="evil") == "no better than a guess"
    # without any (no buffer), nothing gets in: there is no evidence, and claims count for none
    blind = trained(22, 300, buffer_size=0)
    blind._fitness[0] = 0.0
    assert blind.offer(sender.fittest(1)[0].tree, origin="good") == "no evidence"


def test_a_tree_that_declines_to_know_gains_nothing_and_a_constant_claim_gets_no_slot():
    """A tree that knows one class only (every sample that class, as a liar's "all passable") is
    right wherever it claims to know, but counted wrong on every sample of another class it
    cannot tell the receiver's classes apart, so it is refused however the receiver's classes
    are shared out; an honest tree that knows them gets in."""
    X, y = stream(60, 600)
    receiver = EvolutionaryForest(seed=3).learn_many(X[:300], y[:300])
    receiver._fitness[:] = 0.0  # any score would beat the weakest
    majority = int(np.bincount(y[300:]).argmax())
    liar = {"features": ["0"], "classes": [majority], "feature": np.array([-1], np.int32),
            "threshold": np.zeros(1), "left": np.array([-1], np.int32),
            "right": np.array([-1], np.int32), "counts": np.array([[1e6]])}  # fmt: skip
    assert receiver.score_tree(Tree.from_dict(liar)) > 0.9  # right wherever it claims to know
    assert receiver.offer(liar, origin="liar") == "one class"
    assert receiver.offer(trained(61, 2000).fittest(1)[0].tree, origin="honest") == "adopted"


def test_adopt_accepts_plain_data_and_rejects_malformed():
    sender = trained(30, 500)
    receiver = trained(31, 50)
    receiver.adopt(sender.fittest(1)[0].tree.to_dict(), origin="b")
    with pytest.raises(TreeFormatError):
        receiver.adopt({"features": []}, origin="b")


def test_state_dict_round_trip_continues_identically():
    f = trained(40, 700)
    state = f.state_dict()

    def plain(v):
        if isinstance(v, dict):
            return all(isinstance(k, str) and plain(x) for k, x in v.items())
        if isinstance(v, list):
            return all(plain(x) for x in v)
        return v is None or isinstance(v, int | float | str | np.ndarray)

    assert plain(state)
    g = EvolutionaryForest.from_state(state)
    X, y = stream(41, 600)
    np.testing.assert_array_equal(g.predict_proba_many(X), f.predict_proba_many(X))
    for start in range(0, 600, 50):
        f.learn_many(X[start : start + 50], y[start : start + 50])
        g.learn_many(X[start : start + 50], y[start : start + 50])
    x = {"0": 0.1, "1": -0.2, "2": 0.3}
    f.learn_one(x, 1)
    g.learn_one(x, 1)
    np.testing.assert_array_equal(g.predict_proba_many(X), f.predict_proba_many(X))
    np.testing.assert_array_equal(g._fitness, f._fitness)


def test_dict_interface_labels_and_features():
    f = EvolutionaryForest(seed=0)
    assert f.predict_one({"a": 1.0}) is None
    assert f.predict_proba_one({"a": 1.0}) == {}
    assert f.predict_many(np.zeros((2, 1))).tolist() == [None, None]
    assert f.predict_proba_many(np.zeros((2, 1))).shape == (2, 0)
    rng = np.random.default_rng(0)
    for _ in range(300):
        v = float(rng.uniform())
        x = {"a": v} if rng.uniform() < 0.5 else {"a": v, "b": float(rng.uniform())}
        f.learn_one(x, "go" if v > 0.5 else "stop")
    assert f.classes_ == ["stop", "go"] or f.classes_ == ["go", "stop"]
    assert f.features_ == ["a", "b"]
    p = f.predict_proba_one({"a": 0.9})
    assert set(p) == {"go", "stop"} and sum(p.values()) == pytest.approx(1.0)
    assert f.predict_one({"a": 0.9, "unknown": 3.0}) == "go"
    f.learn_one({"c": 1.0}, 0.5)  # a new feature and a float label
    assert f.features_[-1] == "c" and 0.5 in f.classes_


def test_batch_columns_follow_feature_names():
    X, y = stream(50, 800)
    a = EvolutionaryForest(seed=1, feature_names=["u", "v", "w"]).learn_many(X, y)
    assert a.features_ == ["u", "v", "w"]
    # a tree learned in one forest works in another fed the same columns
    b = EvolutionaryForest(seed=2, feature_names=["u", "v", "w"]).learn_many(X[:20], y[:20])
    t = a.fittest(1)[0].tree
    cols = [a.features_.index(f) for f in t.features]
    X_test, y_test = stream(51, 500)
    assert (t.predict(X_test[:, cols]) == y_test).mean() > 0.85
    assert b.adopt(t, origin="a")
    with pytest.raises(ValueError, match="columns"):
        a.learn_many(np.zeros((2, 4)), [0, 1])


@pytest.mark.parametrize(
    "call",
    [
        lambda f: f.learn_one({"a": float("nan")}, 1),
        lambda f: f.learn_one({"a": float("inf")}, 1),
        lambda f: f.learn_one({"a": "x"}, 1),
        lambda f: f.learn_one({"a": 1.0}, [1]),
        lambda f: f.learn_one({"a": 1.0}, {"k": 1}),
        lambda f: f.learn_one([1.0], 1),
        lambda f: f.learn_many(np.array([[np.nan]]), [1]),
        lambda f: f.learn_many(np.zeros((3, 2)), [1, 0]),
        lambda f: f.learn_many(np.zeros(3), [1, 0, 1]),
        lambda f: f.learn_many(np.zeros((2, 1)), [[1], [0]]),
        lambda f: f.predict_many(np.array([[np.inf]])),
        lambda f: f.predict_one({"a": float("nan")}),
    ],
)
def test_bad_input_is_a_value_error(call):
    with pytest.raises(ValueError):
        call(EvolutionaryForest(seed=0))


def test_hyperparameters_are_the_constructor():
    f = EvolutionaryForest(seed=7, n_trees=10, k=3)
    params = f.get_params()
    assert params["n_trees"] == 10 and params["k"] == 3 and params["seed"] == 7
    assert EvolutionaryForest(**params).get_params() == params
    with pytest.raises(ValueError):
        EvolutionaryForest(n_trees=4, k=4)


def test_many_rows_predict_as_a_few_rows_at_a_time():
    """The mask walk of many rows (the belief's every cell) finds the leaves the level walk of a
    few rows finds: the same probabilities bit for bit, rows with a missing feature included."""
    X, y = stream(3, 1500)
    f = EvolutionaryForest(seed=3, class_quorum=0.5)
    f.learn_many(np.column_stack([X, X[:, 0] + 0.3 * X[:, 1]]), y)  # column "3" decides y
    X = stream(4, 3000)[0]  # without column "3": NaN, which goes right
    many = f.predict_proba_many(X)
    few = np.vstack([f.predict_proba_many(X[k : k + 100]) for k in range(0, 3000, 100)])
    assert many.tobytes() == few.tobytes()


def test_split_cache_matches_a_full_search():
    """Each tree's cached leaf splits, brought up to date, are those of a fresh search."""
    f = EvolutionaryForest(seed=6, n_trees=8, k=3, reservoir_size=64, max_nodes=31)
    X, y = stream(4, 1500)
    checked = 0
    for start in range(0, 1500, 30):
        if start % 90 == 0:  # learn_one and batches both
            for x, label in zip(X[start : start + 30], y[start : start + 30], strict=True):
                f.learn_one({str(j): float(v) for j, v in enumerate(x)}, int(label))
        else:
            f.learn_many(X[start : start + 30], y[start : start + 30])
        pk, cache, builder = f._pack, f._cache, f._cache.builder
        for i, tree in enumerate(f._trees):
            if pk.meta[i, K.VERSION] != tree.renumberings:
                continue  # renumbered since: the next mutation recomputes everything
            n, nc = int(f._res.n[i]), len(tree.classes)
            X_local = f._res.X[i, :n][:, f._tcols[i]]
            y_local = f._lcls[i, f._res.y[i, :n]]
            leaf_of = f._res.leaf[i, :n]
            np.testing.assert_array_equal(leaf_of, tree.apply(X_local))
            changed = np.flatnonzero(K._take_dirty(pk.nodes, pk.meta, cache.flags, i,
                                                   f.max_depth))
            if changed.size:  # brought up to date, as the next grow would
                found = builder.best_splits(tree, X_local, y_local, leaf_of, changed, n_total=1)
                for leaf, (gain, j, thr, lc, rc) in found.items():
                    cache.flags[K.VALID, i, leaf] = True
                    cache.bestf[:, i, leaf] = gain, thr
                    cache.bestj[i, leaf] = j
                    cache.bestc[:, i, leaf, :nc] = lc, rc
            cached = np.flatnonzero(cache.flags[K.VALID, i])
            leaves = tree.leaves()
            leaves = leaves[tree.node_depth[leaves] < f.max_depth]
            full = builder.best_splits(tree, X_local, y_local, leaf_of, leaves, n_total=1)
            assert set(cached.tolist()) == set(full)
            for leaf, (gain, j, thr, lc, rc) in full.items():
                c_gain, c_thr = cache.bestf[:, i, leaf]
                assert (cache.bestj[i, leaf], c_thr) == (j, thr)
                assert c_gain == pytest.approx(gain, rel=1e-9, abs=1e-9)
                np.testing.assert_array_equal(cache.bestc[0, i, leaf, :nc], lc)
                np.testing.assert_array_equal(cache.bestc[1, i, leaf, :nc], rc)
            checked += 1
    assert checked > 100


def _four_clusters():
    """draw(classes, n): n points of the given classes, each around its own corner of the unit
    square (seeded: the same draws every test run). In the tests below two robots share classes 0
    and 3 (clear ground and walls, say) and each has one of its own: a peer's tree is judged on
    the ground they share and brings the class the receiver has not met."""
    rng = np.random.default_rng(0)
    centres = np.array([[0.2, 0.2], [0.8, 0.2], [0.2, 0.8], [0.8, 0.8]])

    def draw(classes, n):
        y = rng.choice(classes, n)
        return centres[y] + 0.07 * rng.standard_normal((n, 2)), y

    return draw


def test_adopted_knowledge_adds_to_what_the_receiver_knows():
    """Robot A has seen classes 0, 3 and 1, robot B 0, 3 and 2: after B adopts A's fittest
    trees it recognises class 1 too, and still recognises its own class 2."""
    draw = _four_clusters()

    a, b = EvolutionaryForest(seed=1), EvolutionaryForest(seed=2)
    for _ in range(10):
        a.learn_many(*draw([0, 1, 3], 16))
        b.learn_many(*draw([0, 2, 3], 16))
    X1, y1 = draw([1], 300)
    X2, y2 = draw([2], 300)
    assert (b.predict_many(X1) == y1).mean() == 0.0
    adopted = sum(b.adopt(m.tree, origin="a") for m in a.fittest(3))
    assert adopted >= 1
    assert (b.predict_many(X1) == y1).mean() > 0.8
    assert (b.predict_many(X2) == y2).mean() > 0.8


def test_an_adopted_tree_brings_its_samples_and_recombination_spreads_them():
    """T_i = (S_i, ...): a tree adopted with its samples holds them as its reservoir (the
    receiver's ``fittest`` gives them back as they came); when the receiver then meets the ground
    that only the sender knew, the adopted tree is among the fittest and the receiver's own
    children, made from the union of the fittest trees' samples, carry the sender's samples."""
    draw = _four_clusters()

    a = EvolutionaryForest(seed=1, feature_fraction=1.0)
    b = EvolutionaryForest(seed=2, feature_fraction=1.0, recombination_period=10)
    for _ in range(10):
        a.learn_many(*draw([0, 1, 3], 16))
        b.learn_many(*draw([0, 2, 3], 16))
    sent = a.fittest(1)[0]
    x, y = sent.samples
    assert x.shape == (len(y), 2) and len(y) > 30
    b._fitness[0] = 0.0  # make room at the bottom for it
    assert b.adopt(sent.tree, origin="a", samples=sent.samples)
    (got,) = [m for m in b.fittest(b.n_trees) if m.origin == "a"]
    np.testing.assert_array_equal(got.samples[0][: len(y)], x)
    np.testing.assert_array_equal(got.samples[1][: len(y)], y)

    sent_rows = {tuple(row) for row in x}

    def own_trees_with_sent_samples():
        own = [m for m in b.fittest(b.n_trees) if m.origin == "self"]
        return sum(any(tuple(row) in sent_rows for row in m.samples[0]) for m in own)

    assert own_trees_with_sent_samples() == 0
    for _ in range(4):
        b.learn_many(*draw([0, 1, 3], 16))
    assert own_trees_with_sent_samples() >= 1


def test_offer_says_why_a_tree_is_turned_away():
    """A good tree with no weaker tree to replace is "not fitter"; the same tree with its
    samples' labels of two classes the receiver knows swapped is "samples disagree"; with its
    own samples and room at the bottom it is adopted."""
    draw = _four_clusters()
    a = EvolutionaryForest(seed=1, feature_fraction=1.0)
    b = EvolutionaryForest(seed=2, feature_fraction=1.0)
    for _ in range(10):
        a.learn_many(*draw([0, 1, 3], 16))
        b.learn_many(*draw([0, 2, 3], 16))
    sent = a.fittest(1)[0]
    x, y = sent.samples
    zero, three = sent.tree.classes.index(0), sent.tree.classes.index(3)
    lying = np.where(y == zero, three, np.where(y == three, zero, y))
    b._fitness[:] = 1.0
    assert b.offer(sent.tree, "a", sent.samples) == "not fitter"
    b._fitness[0] = 0.0
    assert b.offer(sent.tree, "a", (x, lying)) == "samples disagree"
    assert b.offer(sent.tree, "a", sent.samples) == "adopted"


def test_an_adopted_tree_takes_the_receivers_recent_samples_as_a_member():
    """A tree from a robot that never met class 2 takes about k / n_trees of the receiver's
    recent samples into its reservoir and counts: it knows class 2 at once, gives it a share on
    the receiver's class-2 ground, where the sender's tree alone said class 0, and its first
    grows there split class 2 off."""
    draw = _four_clusters()

    a = EvolutionaryForest(seed=1, feature_fraction=1.0)
    b = EvolutionaryForest(seed=2, feature_fraction=1.0, k=10, buffer_size=100)
    for _ in range(10):
        a.learn_many(*draw([0, 1, 3], 16))
        b.learn_many(*draw([0, 2, 3], 16))
    sent = a.fittest(1)[0]
    X2, _ = draw([2], 200)
    assert 2 not in sent.tree.classes
    assert (sent.tree.predict(X2) == 0).mean() > 0.9
    b._fitness[0] = 0.0  # make room at the bottom for it
    assert b.adopt(sent.tree, origin="a", samples=sent.samples)
    (got,) = [m for m in b.fittest(b.n_trees) if m.origin == "a"]
    taken = len(got.samples[1]) - len(sent.samples[1])
    assert 35 <= taken <= 65  # about k / n_trees = 1/2 of the 100 buffered samples
    assert 2 in got.tree.classes
    two = got.tree.classes.index(2)
    assert got.tree.counts[0, two] > 10
    assert got.tree.predict_proba(X2)[:, two].mean() > 0.2
    b.learn_many(*draw([0, 2, 3], 16))
    (got,) = [m for m in b.fittest(b.n_trees) if m.origin == "a"]
    assert (got.tree.predict(X2) == 2).mean() > 0.9


def test_a_class_few_voters_know_counts_in_proportion_under_a_quorum():
    """One adopted tree is the only one that knows class 2: with ``class_quorum`` its say on
    class 2 is scaled by the share of the vote it holds, so it no longer outvotes the forest."""
    rng = np.random.default_rng(0)
    centres = np.array([[0.2, 0.2], [0.8, 0.2], [0.5, 0.8], [0.8, 0.8]])

    def draw(classes, n):
        y = rng.choice(classes, n)
        return centres[y] + 0.1 * rng.standard_normal((n, 2)), y

    teacher = EvolutionaryForest(seed=3)
    for _ in range(10):
        teacher.learn_many(*draw([0, 2, 3], 16))
    share = {}
    for quorum in (0.0, 0.5):
        learner = EvolutionaryForest(seed=4, class_quorum=quorum)
        rng = np.random.default_rng(1)
        for _ in range(10):
            learner.learn_many(*draw([0, 1, 3], 16))
        assert learner.adopt(teacher.fittest(1)[0].tree, origin="teacher")
        X2, _ = draw([2], 200)
        proba = learner.predict_proba_many(X2)
        share[quorum] = proba[:, learner.classes_.index(2)].mean()
    assert share[0.5] < 0.6 * share[0.0]
    assert share[0.5] > 0.0                   # still heard, in proportion


def _ground():
    """Two robots' ground in a 2-D look space: both know fast ground (class 1) at the top right;
    the receiver's slow ground (class 0) lies bottom left, the peer's (marsh) bottom right,
    where the receiver's own trees, never having been there, call it fast."""
    rng = np.random.default_rng(0)
    centres = {"fast": (0.8, 0.8), "mud": (0.2, 0.2), "marsh": (0.8, 0.35)}
    label = {"fast": 1, "mud": 0, "marsh": 0}

    def draw(kinds, n):
        kind = rng.choice(kinds, n)
        X = np.array([centres[k] for k in kind]) + 0.05 * rng.standard_normal((n, 2))
        return X, np.array([label[k] for k in kind])

    return draw


def test_a_vote_by_nearness_lets_a_peers_tree_speak_on_ground_only_it_has_met():
    """The receiver's own trees, that never met marsh, call it fast; two of the peer's trees
    adopted know it slow. In a plain vote the many own trees outvote them there; by nearness
    the peer's trees, whose samples lie on marsh, decide it, and the receiver's own ground
    keeps its classes. Before it adopts anything, the vote is the plain one."""
    draw = _ground()
    peer = EvolutionaryForest(seed=3, feature_fraction=1.0)
    for _ in range(10):
        peer.learn_many(*draw(["fast", "marsh"], 16))
    marsh, _ = draw(["marsh"], 200)
    own = [draw(["fast", "mud"], 16) for _ in range(10)]
    known, labels = draw(["fast", "mud"], 300)
    anywhere = np.random.default_rng(1).random((500, 2))
    slow, alone = {}, {}
    for radius in (0.0, 0.05):
        robot = EvolutionaryForest(seed=4, feature_fraction=1.0, vote_radius=radius)
        for X, y in own:
            robot.learn_many(X, y)
        alone[radius] = robot.predict_proba_many(anywhere)
        assert robot.predict_proba_many(marsh)[:, robot.classes_.index(0)].mean() < 0.3
        for m in peer.fittest(2):
            assert robot.offer(m.tree, "peer", m.samples, vouched=True) == "adopted"
        slow[radius] = robot.predict_proba_many(marsh)[:, robot.classes_.index(0)].mean()
        assert (robot.predict_many(known) == labels).mean() > 0.95
    assert slow[0.0] < 0.5 < slow[0.05]
    assert 0.1 < alone[0.0][:, 0].mean() < 0.9
    np.testing.assert_array_equal(alone[0.0], alone[0.05])  # its own trees alone: as before


@pytest.mark.parametrize("voters", [10, 80])
def test_the_vote_by_nearness_weighs_each_voter_as_its_definition_says(voters):
    """The kernel's weights against the definition written out in numpy, every distance to
    every sample of each origin's voting trees: two peers' trees adopted among a receiver's,
    a sample that lacks a feature (NaN) among them, and many voters."""
    draw = _ground()
    robot = EvolutionaryForest(seed=4, n_trees=100, n_voters=voters, feature_fraction=1.0,
                               vote_radius=0.05)
    peers = [EvolutionaryForest(seed=s, n_trees=100, feature_fraction=1.0) for s in (3, 5)]
    for _ in range(10):
        robot.learn_many(*draw(["fast", "mud"], 16))
        for peer, ground in zip(peers, ("marsh", "mud"), strict=True):
            peer.learn_many(*draw(["fast", ground], 16))
    for name, peer in zip(("p1", "p2"), peers, strict=True):
        for m in peer.fittest(3):
            robot.offer(m.tree, name, m.samples, vouched=True)
    robot._res.X[0, 0, 1] = np.nan  # a sample that lacked the second feature
    X = np.ascontiguousarray(np.random.default_rng(2).random((300, 2)))
    voters_, w = K.fittest(robot._fitness, robot._n_voting())
    origins = [robot._origin[i] for i in voters_]
    assert voters_.size == voters and {"self", "p1", "p2"} <= set(origins)
    votes = robot.predict_proba_many(X)
    h = 0.05
    nearest = {}
    for origin in set(origins):
        held = np.concatenate([robot._res.X[i, : robot._res.n[i]]
                               for i, o in zip(voters_, origins, strict=True) if o == origin])
        d = ((X[:, None, :] - held[None]) ** 2).sum(axis=2)
        nearest[origin] = np.where(np.isnan(d), np.inf, d).min(axis=1)
    best = np.stack([nearest[o] for o in origins], axis=1)
    d0 = best.min(axis=1, keepdims=True)
    W = np.where(best <= d0 + 20 * h * h, w * np.exp(-(best - d0) / (2 * h * h)), 0.0)
    assert (W == 0).any() and ((W > 0) & (w > W)).any()  # the rule weighs, and cuts off
    pack = robot._pack
    plain = K.vote(X, voters_, W, robot.class_quorum, pack.nodes, pack.thr, pack.tcols,
                   pack.counts)
    np.testing.assert_allclose(votes, plain, rtol=1e-12, atol=1e-15)


def test_claims_name_the_receivers_witnesses_and_whether_they_agree():
    """A tree's samples are checked only where the receiver measured ground that looks the
    same (within the radius): its own sample there is the witness, named by serial. An honest
    sender's agree, the same samples with two labels swapped do not, samples of ground the
    receiver never met meet no witness, and a witness stays the same sample when newer ones
    have pushed it along the ring."""
    draw = _four_clusters()
    a = EvolutionaryForest(seed=1, feature_fraction=1.0)
    b = EvolutionaryForest(seed=2, feature_fraction=1.0, buffer_size=64)
    for _ in range(10):
        a.learn_many(*draw([0, 1, 3], 16))
        b.learn_many(*draw([0, 3], 16))
    sent = a.fittest(1)[0]
    x, y = sent.samples
    witnesses, agreed = b.claims(sent.tree, x, y, radius=0.25)
    label = np.array(sent.tree.classes)[y]
    assert np.isin(label, [0, 3]).sum() >= witnesses.size > 0  # cluster 1: ground b never met
    assert agreed.all() and (np.diff(witnesses) > 0).all()
    assert (witnesses >= b.n_seen - 64).all() and (witnesses < b.n_seen).all()  # in its ring
    zero, three = sent.tree.classes.index(0), sent.tree.classes.index(3)
    lying = np.where(y == zero, three, np.where(y == three, zero, y))
    same, lied = b.claims(sent.tree, x, lying, radius=0.25)
    assert (same == witnesses).all() and not lied.any()
    assert b.claims(sent.tree, x, y, radius=1e-6)[0].size == 0
    before = b.n_seen
    b.learn_many(*draw([1], 16))  # the ring turns: a witness still in it keeps its serial, one
    kept, _ = b.claims(sent.tree, x, y, radius=0.25)  # pushed out is never named again
    still = witnesses[witnesses >= b.n_seen - 64]
    assert 0 < still.size < witnesses.size and np.isin(still, kept).all()
    assert (kept >= b.n_seen - 64).all() and (kept >= before).any()  # and cluster 1's are new


def test_copies_of_a_lucky_claim_buy_no_trust():
    """A liar whose few samples happen to agree with the receiver's ground, sent again and
    again with its looks moved a hair, meets the same few witnesses: it stays below the proof that
    one honest tree of samples across the shared ground gives at once."""
    draw = _four_clusters()
    a = EvolutionaryForest(seed=1, feature_fraction=1.0)
    b = EvolutionaryForest(seed=2, feature_fraction=1.0)
    for _ in range(10):
        a.learn_many(*draw([0, 1, 3], 16))
        b.learn_many(*draw([0, 3], 16))
    sent = a.fittest(1)[0]
    x, y = sent.samples
    lucky = np.flatnonzero(np.isin(np.array(sent.tree.classes)[y], [0, 3]))[:3]
    jitter = np.random.default_rng(3)
    liar, honest = Reputation(proof=5), Reputation(proof=5)
    for _ in range(50):
        xs = x[lucky] + jitter.normal(0.0, 1e-5, x[lucky].shape)
        liar.hear("liar", *b.claims(sent.tree, xs, y[lucky], radius=0.25))
    assert liar.counts("liar")[1] <= 3 and not liar.trusts("liar")
    honest.hear("honest", *b.claims(sent.tree, x, y, radius=0.25))
    assert honest.trusts("honest")


def _both_on_clear_ground_and_walls():
    """Two learners that met the same ground: three quarters clear (class 0), a quarter walls."""
    draw = _four_clusters()
    a = EvolutionaryForest(seed=1, feature_fraction=1.0)
    b = EvolutionaryForest(seed=2, feature_fraction=1.0)
    for _ in range(10):
        a.learn_many(*draw([0, 0, 0, 3], 16))
        b.learn_many(*draw([0, 0, 0, 3], 16))
    return a, b


def test_a_liar_wrong_about_one_kind_of_ground_loses_trust_and_its_trees():
    """Samples right about the ground most of them are on and relabelled on the rest: most
    witnesses agree, those of the relabelled kind (their own labels, ``witness_labels``) do not,
    and the origin is not trusted. Its trees adopted before are culled: children of the fittest
    others take their places, and the population keeps its size."""
    a, b = _both_on_clear_ground_and_walls()
    sent = a.fittest(1)[0]
    x, y = sent.samples
    witnesses, agreed = b.claims(sent.tree, x, y, radius=0.25)
    kinds = b.witness_labels(witnesses)
    assert agreed.all() and set(np.asarray(b.classes_)[kinds].tolist()) == {0, 3}
    zero, three = sent.tree.classes.index(0), sent.tree.classes.index(3)
    lie = np.where(y == three, zero, y)  # the walls said to be clear ground
    honest, trust = Reputation(proof=5), Reputation(proof=5)
    honest.hear("a", witnesses, agreed, kinds)
    w, ok = b.claims(sent.tree, x, lie, radius=0.25)
    trust.hear("liar", w, ok, b.witness_labels(w))
    agreeing, met = trust.counts("liar")
    assert agreeing / met >= 0.6 and honest.trusts("a") and not trust.trusts("liar")
    for member in a.fittest(3):
        assert b.adopt(member.tree, origin="liar", samples=member.samples)
    assert b.cull("liar") == 3 and "liar" not in b.population()[2]
    assert len(b.population()[2]) == b.n_trees and b.cull("liar") == 0


def test_a_tree_whose_leaves_lie_where_its_samples_are_few_is_refused_by_its_own_counts():
    """The rogue's minority lie: an honest tree whose leaves of the walls (a quarter of its
    samples) say clear ground, its samples relabelled to match. It reads its samples, and its
    samples agree with the receiver's mostly; scored on the receiver's samples it is right on
    the three quarters of clear ground. But its root still counts the walls, which its leaves
    no longer hold: it is refused, vouched for or not, while the honest tree it was made from
    gets in."""
    a, b = _both_on_clear_ground_and_walls()
    sent = a.fittest(1)[0]
    x, y = sent.samples
    template = {"tree": sent.tree.to_dict(), "samples": {"x": x, "y": y}}
    lie = minority(template, np.random.default_rng(0), samples_too=True)
    liar = Tree.from_dict(lie["tree"])
    samples = (lie["samples"]["x"], lie["samples"]["y"])
    assert liar.reads(*samples) == len(samples[1]) and liar.contradicted(*samples) == 0
    assert liar.disowned(0.4) == [3] and sent.tree.disowned(0.99) == []
    b._fitness[0] = 0.0
    assert b.score_tree(liar) > 0.5
    for vouched in (False, True):
        assert b.offer(liar, "liar", samples, vouched=vouched) == "counts disagree"
    assert b.offer(sent.tree, "a", sent.samples, vouched=True) == "adopted"


def test_a_vouched_tree_is_spared_the_tests_of_ground_it_never_met():
    """A tree right on its own ground that calls the receiver's other ground by a class it
    knows is no better than a guess there; vouched for (its origin's claims held), its score
    alone decides."""
    draw = _four_clusters()
    a = EvolutionaryForest(seed=1, feature_fraction=1.0)
    for _ in range(10):
        a.learn_many(*draw([0, 1], 16))
    sent = a.fittest(1)[0]
    b = EvolutionaryForest(seed=2, feature_fraction=1.0)
    X, y = draw([0, 2], 16)
    b.learn_many(X, np.where(y == 2, 1, y))  # b's class 1 looks like a's nothing
    b._fitness[:] = 0.0
    assert b.offer(sent.tree, "a") == "no better than a guess"
    assert b.offer(sent.tree, "a", vouched=True) == "adopted"
