"""Telemetry: its declared interface, that it changes nothing a robot does, and what a real
recording of a real (in-process, MuJoCo) robot holds, read back from the .rrd file."""

from __future__ import annotations

import inspect
from collections import defaultdict
from pathlib import Path

import numpy as np
import pyarrow as pa
import pytest

from swarm.agent.loop import Agent, robot_seeds
from swarm.agent.telemetry import SERIES, NullRecorder, Recorder, Telemetry
from swarm.config import AgentConfig
from swarm.world.maps import from_types
from swarm.world.render import kp_grey, robot_colour
from swarm.world.terrain import TYPE_INDEX
from swarm.world.world import World

ROBOT = 1


def interface() -> set[str]:
    return {name for name, value in vars(Telemetry).items()
            if callable(value) and not name.startswith("_")}


def test_both_recorders_implement_every_call_of_the_interface_and_nothing_else():
    assert {"terrain", "task", "goal_reached", "pose", "belief", "learning", "close"} <= interface()
    for cls in (NullRecorder, Recorder):
        for name in interface():
            declared = inspect.signature(getattr(Telemetry, name)).parameters
            assert inspect.signature(getattr(cls, name)).parameters.keys() == declared.keys(), \
                (cls.__name__, name)
    with pytest.raises(AttributeError):
        NullRecorder().no_such_call(1.0)            # an explicit class, no catch-all


def small_map():
    """Meadow with a strip of mud, two goals a few metres away: a goal is reached in seconds."""
    types = np.full((40, 40), TYPE_INDEX["meadow"])
    types[18:22, 10:30] = TYPE_INDEX["mud"]
    starts = [(0.0, -6.0, np.pi / 2), (0.0, -6.0, np.pi / 2)]
    goals = [[(0.0, 6.0), (4.0, -4.0)], [(0.0, 6.0), (4.0, -4.0)]]
    return from_types("strip", types, starts=starts, goals=goals)


def run(world_map, recorder=None):
    cfg = AgentConfig(map=world_map.name, robot=ROBOT, mode="solo", seed=3, time_limit=60.0)
    world = World(world_map, start=ROBOT, seed=robot_seeds(3, ROBOT)[0])
    return Agent(cfg, world, recorder=recorder).run()


def read(path: Path) -> dict[str, list[dict]]:
    """Every row of every entity of a recording: {entity: [{component or timeline: value}]}."""
    from rerun.chunk import RrdReader

    rows: dict[str, list[dict]] = defaultdict(list)
    for chunk in RrdReader(path).stream():
        batch = chunk.to_record_batch()
        columns = {}
        for field, column in zip(batch.schema, batch.columns):
            meta = field.metadata or {}
            if meta.get(b"rerun:kind") == b"index":
                columns[field.name] = [v / 1e9 for v in column.cast(pa.int64()).to_pylist()]
            elif meta.get(b"rerun:kind") == b"data":
                columns[meta[b"rerun:component"].decode()] = column.to_pylist()
        for i in range(batch.num_rows):
            rows[chunk.entity_path].append({k: v[i] for k, v in columns.items()})
    return rows


def rgba(colour) -> int:
    r, g, b = (int(v) for v in colour)
    return (r << 24) | (g << 16) | (b << 8) | 255


def components(rows: list[dict], name: str) -> list:
    return [row[name] for row in rows if row.get(name) is not None]


def test_a_recorded_robot_does_what_an_unrecorded_one_does_and_the_recording_shows_it(tmp_path):
    world_map = small_map()
    plain = run(world_map)
    path = tmp_path / "robot.rrd"
    recorded = run(world_map, Recorder(path, "test", f"robot{ROBOT}", ROBOT))
    same = {k: v for k, v in plain.__dict__.items() if k not in ("wall_time", "adoptions")}
    assert same == {k: v for k, v in recorded.__dict__.items() if k in same}
    assert recorded.goal_times, "the test wants a goal reached"

    rows = read(path)
    me = f"/robots/robot{ROBOT}"
    (truth,) = components(rows["/truth"], "Image:buffer")
    assert np.array_equal(np.ravel(truth), kp_grey(world_map.kp)[::-1].ravel())
    assert components(rows["/legend"], "TextDocument:text")
    colour = rgba(robot_colour(ROBOT))
    for entity, archetype in (("trajectory", "LineStrips2D"), ("pose", "Arrows2D"),
                              ("start", "Boxes2D"), ("start", "Points2D")):
        assert components(rows[f"{me}/{entity}"], f"{archetype}:colors") == [[colour]], entity
    for goal_colours in components(rows[f"{me}/goals"], "Points2D:colors"):
        assert {c >> 8 for c in goal_colours} == {colour >> 8}     # the robot's, alpha by state
    strips = components(rows[f"{me}/trajectory"], "LineStrips2D:strips")
    assert len(strips[-1][0]) >= len(strips[0][0]) > 0     # the whole way so far, growing

    beliefs = [row for row in rows[f"{me}/belief"] if "Image:buffer" in row]
    times = [row["sim_time"] for row in beliefs]
    assert len(beliefs) >= 2 and times == sorted(times) and times[-1] >= recorded.goal_times[0]
    assert set(times) <= {t for t, _ in recorded.accuracy}      # logged as the belief changed
    greys = set(kp_grey(np.array([0.0, 1.0])).tolist())
    images = [np.ravel(row["Image:buffer"]) for row in beliefs]
    for image in images:         # each an image of the map, in the greys of the true map's
        assert image.size == world_map.kp.size
        assert min(greys) <= image.min() <= image.max() <= max(greys)
    assert len({image.tobytes() for image in images}) >= 2      # a belief that learns

    for name in SERIES:
        series = rows[f"{me}/{name}"]
        assert components(series, "SeriesLines:names") == [[f"robot{ROBOT}"]], name
        times = [row["sim_time"] for row in series if "Scalars:scalars" in row]
        assert times == sorted(times) and times[-1] >= recorded.sim_time - 1.5, name
    samples = [v[0] for v in components(rows[f"{me}/samples"], "Scalars:scalars")]
    assert samples == sorted(samples) and 0 < samples[-1] <= recorded.samples
    accuracy = {a for _, a in recorded.accuracy}
    assert all(v[0] in accuracy for v in components(rows[f"{me}/accuracy"], "Scalars:scalars"))

    labels = [(row["sim_time"], row["Points2D:labels"]) for row in rows[f"{me}/goals"]]
    first, *later = sorted(labels)
    assert first == (0.0, [f"robot{ROBOT} goal 1: next", f"robot{ROBOT} goal 2: later"])
    reached = [t for t, names in later if names == ["", f"robot{ROBOT} goal 2: next"]]
    assert reached == [pytest.approx(recorded.goal_times[0], abs=0.06)]
