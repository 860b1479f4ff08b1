"""Terrain types: what each kind of ground looks like from above, how rough it is, how passable.

Passability classes (``KP_CLASSES``): the steady speed of a robot on the ground, as a fraction
of the commanded speed. The eight types and their class:

========  ====  ================================================================
type      Kp    look
========  ====  ================================================================
meadow    1.0   green, medium texture, smooth
gravel    1.0   grey, coarse texture, rough
sand      0.5   pale beige, fine texture, smooth
scrub     0.5   olive, coarse texture
mud       0.1   brown, fine texture
marsh     0.1   dark teal-green, smooth
rock      0.0   grey like gravel but rougher (a wall: impassable)
thicket   0.0   dark green like marsh/meadow, very coarse (a wall: impassable)
========  ====  ================================================================

Each type's appearance is a mean feature vector and a per-cell spread (natural variation between
cells of the same type). The spreads make the classes overlap on every single feature (gravel and
rock share their colour, meadow, marsh and thicket their hue, sand and mud their texture), so that
no one feature gives the class but all features together nearly do. Kp = 0 types are physical: in
the world they are vertical, frictionless walls ``RAISED_HEIGHT`` tall standing on the cells' edges,
which the robot can neither climb nor tip over on.

>>> [t.name for t in TERRAIN_TYPES if t.kp == 0.0]
['rock', 'thicket']
>>> len(FEATURE_NAMES)
5
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

KP_CLASSES: tuple[float, ...] = (0.0, 0.1, 0.5, 1.0)
FEATURE_NAMES: tuple[str, ...] = ("red", "green", "blue", "texture", "roughness")
RAISED_HEIGHT = 0.6
"""Height (m) of the walls of impassable (Kp = 0) ground above the passable ground."""


@dataclass(frozen=True)
class TerrainType:
    """One kind of ground: passability ``kp``, mean look ``mean`` and its spread between cells."""

    name: str
    kp: float
    mean: tuple[float, ...]
    spread: tuple[float, ...]
    relief: float
    """Amplitude (m) of the small bumps of this ground (passable types only)."""
    description: str = ""


TERRAIN_TYPES: tuple[TerrainType, ...] = (
    #            name       kp   red   green blue  texture rough   spread (per-cell sd)
    TerrainType(
        "meadow",
        1.0,
        (0.36, 0.55, 0.24, 0.40, 0.22),
        (0.05, 0.05, 0.04, 0.08, 0.07),
        0.008,
        "green grass",
    ),
    TerrainType(
        "gravel",
        1.0,
        (0.55, 0.53, 0.49, 0.68, 0.45),
        (0.05, 0.05, 0.05, 0.08, 0.08),
        0.012,
        "grey gravel road",
    ),
    TerrainType(
        "sand",
        0.5,
        (0.76, 0.68, 0.47, 0.24, 0.16),
        (0.06, 0.05, 0.05, 0.08, 0.06),
        0.006,
        "dry sand",
    ),
    TerrainType(
        "scrub",
        0.5,
        (0.50, 0.51, 0.30, 0.60, 0.36),
        (0.05, 0.05, 0.05, 0.08, 0.08),
        0.010,
        "olive scrubland",
    ),
    TerrainType(
        "mud",
        0.1,
        (0.48, 0.38, 0.25, 0.28, 0.28),
        (0.06, 0.05, 0.04, 0.08, 0.07),
        0.008,
        "brown mud",
    ),
    TerrainType(
        "marsh",
        0.1,
        (0.28, 0.44, 0.32, 0.36, 0.14),
        (0.05, 0.05, 0.05, 0.08, 0.06),
        0.005,
        "waterlogged marsh",
    ),
    TerrainType(
        "rock",
        0.0,
        (0.53, 0.51, 0.48, 0.56, 0.70),
        (0.05, 0.05, 0.05, 0.08, 0.09),
        0.0,
        "boulders (impassable)",
    ),
    TerrainType(
        "thicket",
        0.0,
        (0.24, 0.40, 0.20, 0.80, 0.50),
        (0.05, 0.05, 0.04, 0.08, 0.08),
        0.0,
        "dense thicket (impassable)",
    ),
)
TYPE_INDEX: dict[str, int] = {t.name: i for i, t in enumerate(TERRAIN_TYPES)}
TYPE_KP = np.array([t.kp for t in TERRAIN_TYPES])
TYPE_MEAN = np.array([t.mean for t in TERRAIN_TYPES])
TYPE_SPREAD = np.array([t.spread for t in TERRAIN_TYPES])
TYPE_RELIEF = np.array([t.relief for t in TERRAIN_TYPES])
LOOK_NOISE = 0.02
"""Standard deviation of the per-look sensor noise added to a cell's mean appearance."""


def sample_appearance(types: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    """Mean look of cells of the given type indices: type mean plus natural variation (float32)."""
    types = np.asarray(types, dtype=int)
    noise = rng.standard_normal((*types.shape, len(FEATURE_NAMES)))
    return np.clip(TYPE_MEAN[types] + TYPE_SPREAD[types] * noise, 0.0, 1.0).astype(np.float32)


def look(appearance: np.ndarray, rng: np.random.Generator, noise: float = LOOK_NOISE) -> np.ndarray:
    """One noisy look at cells whose mean appearance is given (float32, same shape)."""
    noisy = rng.standard_normal(appearance.shape)
    noisy *= noise                      # in place: the belief looks at all 6,400 cells at once
    noisy += appearance
    return np.clip(noisy, 0.0, 1.0, out=noisy).astype(np.float32)
