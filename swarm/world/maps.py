"""Maps: a grid of terrain cells with heights, looks, true passability, starts and goals.

Three fixed reference maps in the spirit of Manko et al. (2016), Figure 2 — regions of high and low
passability that the straight lines from starts to goals cross — and seeded random maps.
Every map is 40 x 40 m of 0.5 m cells, walled by a border of rock, with a clear start strip
along its -y edge.
Starts and goals are checked reachable through passable cells with a margin for the robot's size.
Everything is built with numpy arrays from fixed seeds: the same name gives the same map.

>>> m = load_map("bands")
>>> m.shape, m.cell_size, len(m.starts), len(m.goals[0])
((80, 80), 0.5, 8, 3)
>>> m.cell_of(np.array([[-20.0, -20.0], [19.9, 0.1]])).tolist()
[[0, 0], [40, 79]]
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from swarm.world.terrain import (
    FEATURE_NAMES,
    RAISED_HEIGHT,
    TERRAIN_TYPES,
    TYPE_INDEX,
    TYPE_KP,
    sample_appearance,
)

CELL_SIZE = 0.5
SIZE_M = 40.0
N_ROBOTS = 8
GOALS_PER_ROBOT = 3
START_ROWS = 6
"""Rows 1..START_ROWS-1 along the -y edge are cleared meadow for the starts."""

_T = TYPE_INDEX


class UnknownMapError(ValueError):
    """A map name that is neither a reference map nor ``random:SEED``."""


@dataclass(frozen=True, eq=False)
class Map:
    """A terrain map. Row 0 is the -y edge, columns run along +x; ``origin``: cell (0,0) corner."""

    name: str
    description: str
    cell_size: float
    origin: tuple[float, float]
    types: np.ndarray
    kp: np.ndarray
    height: np.ndarray
    appearance: np.ndarray
    starts: list[tuple[float, float, float]]
    goals: list[list[tuple[float, float]]]
    feature_names: tuple[str, ...] = FEATURE_NAMES
    seed: int = 0
    traversable: np.ndarray = field(default=None, repr=False)
    """Cells whose centre the robot can occupy: Kp > 0 with all 8 neighbours Kp > 0."""

    @property
    def shape(self) -> tuple[int, int]:
        return self.types.shape

    @property
    def extent(self) -> tuple[float, float, float, float]:
        """(xmin, xmax, ymin, ymax) in metres."""
        rows, cols = self.shape
        x0, y0 = self.origin
        return (x0, x0 + cols * self.cell_size, y0, y0 + rows * self.cell_size)

    def cell_of(self, xy: np.ndarray) -> np.ndarray:
        """(row, col) of the cell containing each point of ``xy`` (..., 2); may be out of bounds."""
        xy = np.asarray(xy, dtype=float)
        ij = np.floor((xy - np.asarray(self.origin)) / self.cell_size).astype(int)
        return ij[..., ::-1]

    def cell_center(self, rows: np.ndarray, cols: np.ndarray) -> np.ndarray:
        """(x, y) of the centres of the cells ``rows``, ``cols`` (broadcast), shape (..., 2)."""
        rows, cols = np.broadcast_arrays(np.asarray(rows), np.asarray(cols))
        x = self.origin[0] + (cols + 0.5) * self.cell_size
        y = self.origin[1] + (rows + 0.5) * self.cell_size
        return np.stack([x, y], axis=-1)

    def in_bounds(self, cells: np.ndarray) -> np.ndarray:
        """Whether each (row, col) of ``cells`` (..., 2) lies on the map."""
        cells = np.asarray(cells)
        rows, cols = self.shape
        return (
            (cells[..., 0] >= 0)
            & (cells[..., 0] < rows)
            & (cells[..., 1] >= 0)
            & (cells[..., 1] < cols)
        )


# ---------------------------------------------------------------- grid helpers (all numpy)


def _grid(n: int) -> tuple[np.ndarray, np.ndarray]:
    """x, y (m) of the cell centres of an n x n map centred on the origin."""
    c = -SIZE_M / 2 + (np.arange(n) + 0.5) * CELL_SIZE
    y, x = np.meshgrid(c, c, indexing="ij")
    return x, y


def _smooth_noise(rng: np.random.Generator, shape: tuple[int, int], sigma: float) -> np.ndarray:
    """Gaussian-filtered white noise (periodic), zero mean and unit standard deviation."""
    white = rng.standard_normal(shape)
    fy = np.fft.fftfreq(shape[0])[:, None]
    fx = np.fft.fftfreq(shape[1])[None, :]
    kernel = np.exp(-2.0 * (np.pi * sigma) ** 2 * (fx**2 + fy**2))
    smooth = np.fft.ifft2(np.fft.fft2(white) * kernel).real
    return (smooth - smooth.mean()) / (smooth.std() + 1e-12)


def _neighbours_all(mask: np.ndarray) -> np.ndarray:
    """True where the cell and its 8 neighbours are all True (outside the grid counts False)."""
    p = np.pad(mask, 1, constant_values=False)
    out = np.ones_like(mask)
    rows, cols = mask.shape
    for dr in (0, 1, 2):
        for dc in (0, 1, 2):
            out &= p[dr : dr + rows, dc : dc + cols]
    return out


def flood_fill(mask: np.ndarray, seeds: np.ndarray) -> np.ndarray:
    """Cells of ``mask`` 8-connected to any of the ``seeds`` (n, 2) cells, by repeated dilation."""
    reached = np.zeros_like(mask)
    seeds = np.asarray(seeds).reshape(-1, 2)
    reached[seeds[:, 0], seeds[:, 1]] = True
    reached &= mask
    rows, cols = mask.shape
    while True:
        p = np.pad(reached, 1, constant_values=False)
        grown = reached.copy()
        for dr in (0, 1, 2):
            for dc in (0, 1, 2):
                grown |= p[dr : dr + rows, dc : dc + cols]
        grown &= mask
        if np.array_equal(grown, reached):
            return reached
        reached = grown


def traversable_mask(kp: np.ndarray) -> np.ndarray:
    """Cells the robot's centre can occupy: Kp > 0 here and in all 8 neighbours (robot margin)."""
    return _neighbours_all(kp > 0)


# ---------------------------------------------------------------- terrain layouts


def _background(rng: np.random.Generator, n: int) -> np.ndarray:
    """Meadow with patches of gravel."""
    types = np.full((n, n), _T["meadow"])
    types[_smooth_noise(rng, (n, n), 3.0) > 0.9] = _T["gravel"]
    return types


def _pick(noise: np.ndarray, a: str, b: str) -> np.ndarray:
    """Type ``a`` where the noise is positive, else ``b``."""
    return np.where(noise > 0, _T[a], _T[b])


def _layout_bands(rng: np.random.Generator, n: int) -> np.ndarray:
    """Bands across the map (mud/marsh, a rock wall, sand/scrub, marsh) each with a few gaps."""
    x, y = _grid(n)
    types = _background(rng, n)
    wave = 1.2 * _smooth_noise(rng, (n, n), 4.0)
    mix = _smooth_noise(rng, (n, n), 2.0)

    def band(y0: float, y1: float, gaps: list[tuple[float, float]]) -> np.ndarray:
        inside = (y + wave >= y0) & (y + wave < y1)
        for g0, g1 in gaps:
            inside &= ~((x >= g0) & (x < g1))
        return inside

    b = band(-11, -6, [(-17, -13), (11, 15)])
    types[b] = _pick(mix, "mud", "marsh")[b]
    b = band(-1.5, 1.0, [(-4, -0.5), (14, 17.5)])
    types[b] = _pick(mix, "rock", "thicket")[b]
    b = band(4, 8.5, [(-12, -8), (6, 9)])
    types[b] = _pick(mix, "sand", "scrub")[b]
    b = band(12, 15.5, [(-1, 3), (-18, -15)])
    types[b] = _pick(mix, "marsh", "mud")[b]
    return types


def _layout_islands(rng: np.random.Generator, n: int) -> np.ndarray:
    """Islands of every kind of hard ground scattered over a meadow."""
    types = _background(rng, n)
    blobs = _smooth_noise(rng, (n, n), 3.5)
    kind = _smooth_noise(rng, (n, n), 7.0)
    # six kinds of island, chosen by a coarser field split at its quantiles
    order = np.array([_T[k] for k in ("rock", "mud", "sand", "marsh", "scrub", "thicket")])
    edges = np.quantile(kind, np.linspace(0, 1, 7)[1:-1])
    island = blobs > 0.35
    types[island] = order[np.searchsorted(edges, kind)][island]
    return types


def _layout_corridor(rng: np.random.Generator, n: int) -> np.ndarray:
    """A marsh and mud plain with sand patches and outcrops, crossed by a winding firm corridor."""
    x, y = _grid(n)
    types = _pick(_smooth_noise(rng, (n, n), 3.0), "marsh", "mud")
    types[_smooth_noise(rng, (n, n), 3.0) > 1.0] = _T["sand"]
    outcrop = _smooth_noise(rng, (n, n), 2.5) > 1.5
    types[outcrop] = _pick(_smooth_noise(rng, (n, n), 2.0), "rock", "thicket")[outcrop]
    centre = 11.0 * np.sin(2 * np.pi * (y + 20) / 26.0)
    path = np.abs(x - centre) < 2.2
    types[path] = _pick(_smooth_noise(rng, (n, n), 2.0) - 0.6, "gravel", "meadow")[path]
    # a cross-link near the top so that goals on both sides stay reachable
    link = (np.abs(y - 15.0) < 1.6) & (np.abs(x) < 16)
    types[link] = _T["meadow"]
    return types


def _layout_random(rng: np.random.Generator, n: int) -> np.ndarray:
    """Random regions of all types from two smooth noise fields."""
    types = _background(rng, n)
    a = _smooth_noise(rng, (n, n), rng.uniform(2.5, 5.0))
    kind = _smooth_noise(rng, (n, n), rng.uniform(4.0, 8.0))
    hard = a > rng.uniform(0.1, 0.6)
    names = ["rock", "mud", "sand", "marsh", "scrub", "thicket"]
    rng.shuffle(names)
    order = np.array([_T[k] for k in names])
    edges = np.quantile(kind, np.linspace(0, 1, 7)[1:-1])
    types[hard] = order[np.searchsorted(edges, kind)][hard]
    return types


# ---------------------------------------------------------------- starts and goals


def _starts(n: int) -> list[tuple[float, float, float]]:
    """Eight starts along the cleared strip at the -y edge, facing +y."""
    xs = np.linspace(-15.75, 15.75, N_ROBOTS)
    y = -SIZE_M / 2 + CELL_SIZE * (START_ROWS / 2 + 0.5)
    return [(float(x), float(y), float(np.pi / 2)) for x in xs]


def _goals(
    rng: np.random.Generator, m_types: np.ndarray, reachable: np.ndarray, kp: np.ndarray
) -> list[list[tuple[float, float]]]:
    """Three goals a robot: one in each third of the map (from -y to +y), each robot in its own
    column of the map per third, the columns shuffled per third so that paths cross the map."""
    n = m_types.shape[0]
    rows_lo = START_ROWS + 4
    band_edges = np.linspace(rows_lo, n - 2, GOALS_PER_ROBOT + 1).astype(int)
    col_edges = np.linspace(2, n - 2, N_ROBOTS + 1).astype(int)
    good = reachable & (kp >= 1.0)
    ok = reachable
    goals: list[list[tuple[float, float]]] = [[] for _ in range(N_ROBOTS)]
    c = -SIZE_M / 2 + (np.arange(n) + 0.5) * CELL_SIZE
    for k in range(GOALS_PER_ROBOT):
        perm = rng.permutation(N_ROBOTS)
        r0, r1 = band_edges[k], band_edges[k + 1]
        for i in range(N_ROBOTS):
            c0, c1 = col_edges[perm[i]], col_edges[perm[i] + 1]
            region = np.zeros_like(reachable)
            region[r0:r1, c0:c1] = True
            cand = np.argwhere(region & good)
            if len(cand) == 0:
                cand = np.argwhere(region & ok)
            if len(cand) == 0:  # nothing reachable in the region: the nearest reachable cell
                centre = np.array([(r0 + r1) / 2, (c0 + c1) / 2])
                allc = np.argwhere(ok)
                cand = allc[[np.argmin(((allc - centre) ** 2).sum(1))]]
            r, cc = cand[rng.integers(len(cand))]
            goals[i].append((float(c[cc]), float(c[r])))
    return goals


# ---------------------------------------------------------------- building


def _heights(types: np.ndarray) -> np.ndarray:
    """Cell heights (m): passable ground at 0, impassable ground raised (the world builds it as
    wall boxes of this height, not as heightfield relief)."""
    return np.where(TYPE_KP[types] == 0.0, RAISED_HEIGHT, 0.0)


def _build(
    name: str, description: str, layout: Callable[[np.random.Generator, int], np.ndarray], seed: int
) -> Map:
    """A map from a layout: cleared start strip, rock border, generated starts and goals."""
    n = int(round(SIZE_M / CELL_SIZE))
    rng = np.random.default_rng(seed)
    types = layout(rng, n).astype(np.int64)
    types[1:START_ROWS, 1:-1] = _T["meadow"]  # the start strip
    return from_types(name, types, seed=seed, description=description, rng=rng)


def from_types(
    name: str,
    types: np.ndarray,
    *,
    starts: list[tuple[float, float, float]] | None = None,
    goals: list[list[tuple[float, float]]] | None = None,
    seed: int = 0,
    description: str = "",
    cell_size: float = CELL_SIZE,
    rng: np.random.Generator | None = None,
) -> Map:
    """A map from a grid of terrain type indices (a rock border is added around it).

    Starts default to eight along the -y edge, goals to three per robot drawn over the map; both
    must lie on cells reachable from the starts.
    """
    rng = np.random.default_rng(seed) if rng is None else rng
    types = np.array(types, dtype=np.int64)
    rows, cols = types.shape
    types[[0, -1], :] = _T["rock"]
    types[:, [0, -1]] = _T["rock"]
    kp = TYPE_KP[types].astype(float)
    origin = (-cols * cell_size / 2, -rows * cell_size / 2)
    starts = _starts(rows) if starts is None else [tuple(map(float, s)) for s in starts]
    traversable = traversable_mask(kp)
    start_xy = np.array([s[:2] for s in starts])
    start_cells = np.floor((start_xy - origin) / cell_size).astype(int)[:, ::-1]
    reachable = flood_fill(traversable, start_cells)
    if goals is None:
        goals = _goals(rng, types, reachable, kp)
    appearance = sample_appearance(types, rng)
    height = _heights(types)
    for a in (types, kp, appearance, traversable, height):
        a.setflags(write=False)
    return Map(
        name=name,
        description=description,
        cell_size=cell_size,
        origin=origin,
        types=types,
        kp=kp,
        height=height,
        appearance=appearance,
        starts=list(starts),
        goals=[list(g) for g in goals],
        seed=seed,
        traversable=traversable,
    )


_REFERENCE: dict[str, tuple[str, Callable[[np.random.Generator, int], np.ndarray], int]] = {
    "bands": ("four bands of hard ground across the map, each with a few gaps", _layout_bands, 11),
    "islands": (
        "islands of every kind of hard ground scattered over a meadow",
        _layout_islands,
        12,
    ),
    "corridor": (
        "a marsh plain crossed by one winding corridor of firm ground",
        _layout_corridor,
        13,
    ),
}
MAP_NAMES: tuple[str, ...] = tuple(_REFERENCE)
MAP_DESCRIPTIONS: dict[str, str] = {k: v[0] for k, v in _REFERENCE.items()}
_cache: dict[str, Map] = {}


def random_map(seed: int) -> Map:
    """A random map from ``seed`` (also ``load_map(f"random:{seed}")``)."""
    name = f"random:{int(seed)}"
    if name not in _cache:
        _cache[name] = _build(
            name, "random regions of every terrain type", _layout_random, 1000 + int(seed)
        )
    return _cache[name]


def load_map(name: str) -> Map:
    """A reference map by name, or ``random:SEED``; UnknownMapError lists the known names."""
    if name in _REFERENCE:
        if name not in _cache:
            desc, layout, seed = _REFERENCE[name]
            _cache[name] = _build(name, desc, layout, seed)
        return _cache[name]
    if name.startswith("random:"):
        try:
            seed = int(name.split(":", 1)[1])
        except ValueError:
            seed = None
        if seed is not None and seed >= 0:
            return random_map(seed)
    raise UnknownMapError(
        f"unknown map {name!r}; known maps: {', '.join(MAP_NAMES)}, random:SEED (SEED >= 0)"
    )


def type_names(types: np.ndarray) -> np.ndarray:
    """Names of terrain type indices (for pictures and reports)."""
    return np.array([t.name for t in TERRAIN_TYPES])[types]
