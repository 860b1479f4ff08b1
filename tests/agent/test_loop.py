"""The agent loop in-process, on real MuJoCo worlds (no network: blind, solo, oracle)."""

from __future__ import annotations

import json

import numpy as np
import pytest

from swarm.agent.loop import GROUND_BELIEF_EVERY, Agent, robot_seeds
from swarm.config import AgentConfig
from swarm.world.maps import MAP_NAMES, from_types, load_map
from swarm.world.terrain import TYPE_INDEX
from swarm.world.world import World


def run(world_map, mode, robot=0, seed=0, time_limit=400.0, **kwargs):
    cfg = AgentConfig(map=world_map.name, robot=robot, mode=mode, seed=seed,
                      time_limit=time_limit)
    world = World(world_map, start=robot, seed=robot_seeds(seed, robot)[0])
    return Agent(cfg, world, **kwargs).run()


def mud_crossing_map():
    """Meadow with a wide mud band between the start and goals that a detour avoids."""
    types = np.full((40, 40), TYPE_INDEX["meadow"])
    types[16:26, 8:32] = TYPE_INDEX["mud"]
    return from_types("mud-crossing", types, starts=[(0.0, -7.0, np.pi / 2)],
                      goals=[[(0.0, 7.0), (0.0, -7.0), (0.0, 7.0)]])


@pytest.mark.parametrize("name", MAP_NAMES)
def test_oracle_reaches_every_goal_on_every_reference_map(name):
    record = run(load_map(name), "oracle")
    assert record.finished and record.status == "finished"
    assert len(record.goal_times) == record.goals == 3
    assert record.goal_times == sorted(record.goal_times)
    assert record.goal_times[-1] < 400.0
    assert record.accuracy[-1][1] == 1.0            # the oracle's belief is the truth


def test_solo_learns_to_avoid_mud_and_beats_blind():
    world_map = mud_crossing_map()
    blind = run(world_map, "blind", time_limit=600)
    solo = run(world_map, "solo", time_limit=600)
    assert blind.finished and solo.finished
    assert solo.samples > 50
    assert solo.goal_times[-1] < 0.8 * blind.goal_times[-1]
    assert solo.accuracy[-1][1] > blind.accuracy[-1][1]
    for record in (blind, solo):         # every control period is on one ground type
        assert set(record.time_on) <= {"meadow", "mud"}
        assert sum(record.time_on.values()) == pytest.approx(record.sim_time, abs=1e-6)
    assert solo.time_on["mud"] < 0.5 * blind.time_on["mud"]     # it learned to go round
    # the belief on each ground type, noted at most once every GROUND_BELIEF_EVERY sim s (at
    # a belief's refresh): blind believes everything passable to the end; solo comes to
    # believe mud slow
    for record in (blind, solo):
        slots = [t // GROUND_BELIEF_EVERY for t, _ in record.ground_belief]
        assert slots == sorted(set(slots)) and slots[0] == 0
    assert len(solo.ground_belief) > 0.8 * solo.sim_time / GROUND_BELIEF_EVERY
    assert all(set(kp.values()) == {1.0} for _, kp in blind.ground_belief)
    assert solo.ground_belief[0][1]["mud"] == 1.0
    assert solo.ground_belief[-1][1]["mud"] < 0.3 < 0.9 < solo.ground_belief[-1][1]["meadow"]


def test_same_seed_same_run():
    world_map = mud_crossing_map()
    a = run(world_map, "solo", seed=5, time_limit=60)
    b = run(world_map, "solo", seed=5, time_limit=60)
    assert (a.goal_times, a.distance, a.samples) == (b.goal_times, b.distance, b.samples)


def test_checkpoint_and_resume_restore_the_forest_exactly(tmp_path):
    world_map = mud_crossing_map()
    cfg = AgentConfig(map=world_map.name, mode="solo", time_limit=40)
    original = Agent(cfg, World(world_map, start=0, seed=1), out_dir=tmp_path)
    record = original.run()
    saved = json.loads((tmp_path / "robot0.json").read_text())
    assert saved["samples"] == record.samples > 0 and saved["status"] == "time_limit"
    resumed = Agent(cfg, World(world_map, start=0, seed=1), out_dir=tmp_path, resume=True)
    fresh = Agent(cfg, World(world_map, start=0, seed=1), out_dir=tmp_path)
    X = original.world.features(np.argwhere(np.ones(world_map.shape, dtype=bool)))
    assert resumed.forest.n_seen == original.forest.n_seen == record.samples
    assert fresh.forest.n_seen == 0
    np.testing.assert_array_equal(resumed.forest.predict_proba_many(X),
                                  original.forest.predict_proba_many(X))


@pytest.mark.parametrize("mode", ["solo", "blind"])
def test_a_resumed_run_goes_on_exactly_as_the_run_never_stopped(tmp_path, mode):
    """Stopped at sim 30 (its last checkpoint) and resumed with the full time limit: the record
    (goal times, samples, stuck, accuracy over time...) and the forest are those of a run that
    never stopped; only the wall time and the note of the resume differ."""
    world_map = mud_crossing_map()

    def agent(time_limit, out, resume=False):
        cfg = AgentConfig(map=world_map.name, mode=mode, seed=5, time_limit=time_limit)
        return Agent(cfg, World(world_map, start=0, seed=robot_seeds(5, 0)[0]), out_dir=out,
                     resume=resume)

    (tmp_path / "whole").mkdir()
    (tmp_path / "stopped").mkdir()
    whole = agent(80, tmp_path / "whole")
    whole.run()
    agent(30, tmp_path / "stopped").run()
    resumed = agent(80, tmp_path / "stopped", resume=True)
    assert resumed.record.sim_time == pytest.approx(30.0, abs=0.06)
    resumed.run()
    saved = {name: json.loads((tmp_path / name / "robot0.json").read_text())
             for name in ("whole", "stopped")}
    assert saved["stopped"].pop("resumed") == [{"from": round(resumed.record.resumed[0]["from"],
                                                              3)}]
    assert "resumed" not in saved["whole"]
    for record in saved.values():
        record.pop("wall_time")
    assert saved["stopped"] == saved["whole"]
    assert saved["whole"]["samples"] > 0 and saved["whole"]["goal_times"]
    X = whole.world.features(np.argwhere(np.ones(world_map.shape, dtype=bool)))
    if mode == "solo":
        np.testing.assert_array_equal(resumed.forest.predict_proba_many(X),
                                      whole.forest.predict_proba_many(X))
