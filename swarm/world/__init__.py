"""The world: terrain types, maps, the MuJoCo robot on them, and passability labels.

Imports no other swarm package. Kp (``Map.kp``) is hidden state: only the world, oracle mode and
scoring read it; the robot measures its speed.
"""

from swarm.world.labels import Labeler
from swarm.world.maps import MAP_NAMES, Map, UnknownMapError, load_map, random_map
from swarm.world.terrain import FEATURE_NAMES, KP_CLASSES, TERRAIN_TYPES
from swarm.world.world import (
    CONTROL_PERIOD,
    MAX_WHEEL_SPEED,
    ROBOT_RADIUS,
    WHEEL_BASE,
    WHEEL_RADIUS,
    Observation,
    SimulationDiverged,
    World,
)

__all__ = [
    "CONTROL_PERIOD",
    "FEATURE_NAMES",
    "KP_CLASSES",
    "MAP_NAMES",
    "MAX_WHEEL_SPEED",
    "ROBOT_RADIUS",
    "TERRAIN_TYPES",
    "WHEEL_BASE",
    "WHEEL_RADIUS",
    "Labeler",
    "Map",
    "Observation",
    "SimulationDiverged",
    "UnknownMapError",
    "World",
    "load_map",
    "random_map",
]
