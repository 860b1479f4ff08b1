from __future__ import annotations

import collections

import numpy as np
import pytest

from swarm.world.check import patch_map, stripes_map
from swarm.world.labels import Labeler, ratio_class
from swarm.world.world import World


def test_ratio_class_log_nearest():
    assert ratio_class(1.05) == 1.0
    assert ratio_class(0.8) == 1.0
    assert ratio_class(0.6) == 0.5
    assert ratio_class(0.3) == 0.5
    assert ratio_class(0.15) == 0.1
    assert ratio_class(0.0) == 0.1


def test_blocked_gives_class_zero():
    assert Labeler.blocked((3, 4)) == ((3, 4), 0.0)
    assert Labeler.blocked(np.array([3, 4])) == ((3, 4), 0.0)


@pytest.fixture(scope="module")
def confusion():
    """Labels from driving straight and weaving across stripes of every passable type."""
    m = stripes_map()
    conf = collections.Counter()
    for start, weave in ((0, 0.0), (1, 0.15)):
        w = World(m, start, seed=0)
        obs = w.reset()
        lab = Labeler()
        for _ in range(1500):
            d = weave * np.sin(obs.time * 0.7)
            obs = w.step((0.8 - d, 0.8 + d))
            for cell, k in lab.update(obs):
                conf[(float(m.kp[cell]), k)] += 1
    return conf


@pytest.mark.parametrize("kp", [0.1, 0.5, 1.0])
def test_labeler_accuracy_per_class(confusion, kp):
    total = sum(v for (t, _), v in confusion.items() if t == kp)
    right = confusion[(kp, kp)]
    assert total >= 8
    assert right / total >= 0.9, dict(confusion)


def test_no_samples_while_turning_or_stopped():
    m = stripes_map()
    w = World(m, 0, seed=0)
    w.reset()
    lab = Labeler()
    samples = []
    for _ in range(100):
        samples += lab.update(w.step((-0.4, 0.4)))
    for _ in range(40):
        samples += lab.update(w.step((0.0, 0.0)))
    assert samples == []


def test_slow_ground_is_labelled_before_the_robot_leaves_the_cell():
    w = World(patch_map("mud"), 0, seed=0)
    obs = w.reset()
    lab = Labeler(label_after=0.5)
    early, given = [], []
    for _ in range(400):                      # 20 s at 0.1 m/s: about 4 cells
        obs = w.step((0.8, 0.8))
        for cell, k in lab.update(obs):
            given.append(cell)
            if cell == tuple(obs.cell):
                early.append(k)
    assert early and all(k == 0.1 for k in early)
    assert len(given) == len(set(given))     # one sample per visit, not another on leaving
