from __future__ import annotations

import numpy as np
import pytest

from swarm.world.check import overlap_sample, single_feature_accuracy, stump_accuracy
from swarm.world.maps import MAP_NAMES, load_map
from swarm.world.terrain import KP_CLASSES, TERRAIN_TYPES


def test_types_cover_all_classes():
    assert KP_CLASSES == (0.0, 0.1, 0.5, 1.0)
    assert len(TERRAIN_TYPES) >= 6
    for k in KP_CLASSES:
        assert sum(t.kp == k for t in TERRAIN_TYPES) >= 2


@pytest.fixture(scope="module")
def sample():
    maps = [load_map(n) for n in MAP_NAMES]
    X, y = overlap_sample(maps, 1500, seed=0)
    Xt, yt = overlap_sample(maps, 750, seed=1)
    return X, y, Xt, yt


def test_no_single_feature_separates(sample):
    X, y, Xt, yt = sample
    acc = single_feature_accuracy(X, y, Xt, yt)
    assert acc.max() < 0.8, acc
    assert stump_accuracy(X, y, Xt, yt) < 0.8


def test_depth8_tree_separates(sample):
    tree = pytest.importorskip("swarm.agent.tree")
    X, y, Xt, yt = sample
    model = tree.Tree.fit(X, y, max_depth=8)
    acc = float(np.mean(np.asarray(model.predict(Xt)) == yt))
    assert acc > 0.9, acc
