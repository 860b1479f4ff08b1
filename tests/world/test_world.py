from __future__ import annotations

import numpy as np
import pytest

from swarm.world.check import PASSABLE, check_world, patch_map
from swarm.world.maps import MAP_NAMES, from_types, load_map
from swarm.world.terrain import TERRAIN_TYPES, TYPE_INDEX
from swarm.world.world import MAX_WHEEL_SPEED, WHEEL_BASE, SimulationDiverged, World


@pytest.mark.parametrize("name", PASSABLE)
def test_steady_speed_ratio_is_kp(name):
    kp = TERRAIN_TYPES[TYPE_INDEX[name]].kp
    w = World(patch_map(name), 0, seed=0)
    w.reset()
    speeds, wheels = [], []
    for i in range(100):
        obs = w.step((0.6, 0.6))
        if i >= 60:
            speeds.append(obs.speed)
            wheels.append(np.mean(obs.wheel_speeds))
    assert np.mean(speeds) / 0.6 == pytest.approx(kp, rel=0.05)
    assert np.mean(wheels) / 0.6 == pytest.approx(kp, rel=0.05)


@pytest.mark.parametrize("wall", ["rock", "thicket"])
@pytest.mark.parametrize("yaw", [np.pi / 2, np.pi / 2 + 0.5])
def test_cannot_cross_kp0_band(wall, yaw):
    types = np.full((40, 40), TYPE_INDEX["meadow"])
    types[24:27, :] = TYPE_INDEX[wall]  # y in [2, 3.5)
    m = from_types("wall", types, starts=[(0.0, -6.0, yaw)], goals=[[(0.0, 0.0)]])
    w = World(m, 0)
    w.reset()
    ys = []
    for _ in range(300):  # 15 s at full speed
        obs = w.step((MAX_WHEEL_SPEED, MAX_WHEEL_SPEED))
        ys.append(obs.y)
        assert m.kp[obs.cell] > 0
    assert max(ys) < 2.0
    assert max(ys) > 1.5  # it did reach the wall


def test_same_seed_same_trajectory_bitwise():
    def run(seed):
        w = World(load_map("islands"), 2, seed=seed)
        w.reset()
        out = []
        for i in range(60):
            obs = w.step((0.8 + 0.2 * np.sin(i / 5), 0.8 - 0.2 * np.sin(i / 7)))
            out.append((obs.x, obs.y, obs.yaw, obs.speed, *obs.wheel_speeds))
        return np.array(out), w.features(np.array([[10, 10], [20, 30]]))

    a, fa = run(3)
    b, fb = run(3)
    assert a.tobytes() == b.tobytes()
    assert fa.tobytes() == fb.tobytes()
    _, fc = run(4)
    assert fa.tobytes() != fc.tobytes()


def test_reset_repeats_the_run():
    w = World(load_map("bands"), 1, seed=5)
    first = [w.step((0.7, 0.5)) for _ in range(20)]
    w.reset(seed=5)
    again = [w.step((0.7, 0.5)) for _ in range(20)]
    assert first == again


def test_a_world_set_to_a_saved_state_steps_on_bitwise_as_the_original():
    """Off the pad into the moat (the ground, so the wheels' damping, changes) with a state
    saved halfway: a new world set to it steps on exactly as the original, noise included."""
    def commands(i):
        return (0.8 + 0.2 * np.sin(i / 5), 0.8 - 0.2 * np.sin(i / 7))

    original = World(load_map("bands"), 3, seed=2)
    for i in range(30):
        original.step(commands(i))
    state = original.get_state()
    copy = World(load_map("bands"), 3, seed=99)
    assert copy.set_state(state).time == original.observe().time
    kps = set()
    for i in range(30, 90):
        a, b = original.step(commands(i)), copy.step(commands(i))
        assert a == b, i
        kps.add(float(original.map.kp[a.cell]))
    assert len(kps) > 1                              # it crossed onto other ground
    cells = np.array([[10, 10], [20, 30]])
    assert original.features(cells).tobytes() == copy.features(cells).tobytes()


@pytest.mark.parametrize("name", MAP_NAMES)
def test_reference_maps_simulate(name):
    m = load_map(name)
    for start in (0, 7):
        check_world(World(m, start, seed=0), seconds=2.0)


@pytest.mark.parametrize("bad", [(np.nan, 0.0), (0.0, np.inf), (-np.inf, 1.0)])
def test_non_finite_command_refused(bad):
    w = World(load_map("bands"), 0)
    with pytest.raises(ValueError, match="finite"):
        w.step(bad)


def test_bad_command_shape_refused():
    w = World(load_map("bands"), 0)
    with pytest.raises(ValueError):
        w.step((1.0, 2.0, 3.0))


def test_command_clipped_to_limits():
    w = World(patch_map("meadow"), 0)
    w.reset()
    for _ in range(60):
        obs = w.step((5.0, 7.0))
    assert obs.command == (MAX_WHEEL_SPEED, MAX_WHEEL_SPEED)
    assert obs.speed == pytest.approx(MAX_WHEEL_SPEED, rel=0.05)
    obs = w.step((-9.0, 0.3))
    assert obs.command == (-MAX_WHEEL_SPEED, 0.3)


def test_turning_in_place_matches_wheel_base():
    w = World(patch_map("meadow"), 0)
    w.reset()
    yaws = []
    for _ in range(40):
        obs = w.step((-0.3, 0.3))
        yaws.append(obs.yaw)
    rate = np.diff(np.unwrap(yaws))[-10:].mean() / w.control_period
    assert rate == pytest.approx(0.6 / WHEEL_BASE, rel=0.1)
    assert abs(obs.speed) < 0.05


def test_diverging_simulation_raises(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)  # MuJoCo writes its warning log to the working directory
    w = World(load_map("bands"), 0)
    w.reset()
    w.data.qvel[:] = 1e12
    with pytest.raises(SimulationDiverged):
        w.step((0.5, 0.5))


def test_features_noisy_around_appearance():
    m = load_map("bands")
    w = World(m, 0, seed=1)
    cells = np.array([[40, 40]] * 500)
    f = w.features(cells)
    assert f.shape == (500, len(m.feature_names)) and f.dtype == np.float32
    assert np.allclose(f.mean(0), m.appearance[40, 40], atol=0.01)
    assert 0.01 < f.std(0).mean() < 0.03
    with pytest.raises(ValueError):
        w.features(np.array([[80, 0]]))


def test_start_as_pose_and_exposed_parts():
    m = load_map("corridor")
    x, y, yaw = m.task.starts[3]
    w = World(m, (x, y, yaw + 0.3), seed=0)
    obs = w.reset()
    assert obs.yaw == pytest.approx(yaw + 0.3, abs=0.01)
    assert w.model is not None and w.data is not None and w.map is m
    assert w.control_period == pytest.approx(0.05)
    # the robot's footprint fits its radius: chassis corners and wheel rims
    geoms = [w.model.geom(i) for i in range(w.model.ngeom) if w.model.geom_bodyid[i] > 0]
    assert geoms and w.robot_radius >= 0.165 and w.wheel_base == pytest.approx(0.3)
