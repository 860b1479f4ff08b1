"""Maps: a grid of terrain cells with heights, looks, true passability, starts and goals.

Three fixed reference maps in the spirit of Manko et al. (2016), Figure 2 — regions of high and low
passability that the straight lines from starts to goals cross — and seeded random maps.
Every map is 40 x 40 m of 0.5 m cells, walled by a border of rock. A layout draws where ground is
firm, slow or a wall; each quarter of the map decides which kinds its slow ground is
(``REGION_GROUND``). Robots start in the corners, each on a pad in a moat of a ground of its own
(``HOME_GROUND``) inside a clearing, and tour the other quarters clockwise, so that each robot first
learns a different ground and later meets ground that another robot learned first.
Starts and goals (the map's :class:`~swarm.world.task.Task`) are checked reachable through
passable cells with a margin for the robot's size. Everything is built with numpy arrays from fixed
seeds: the same name gives the same map. A reference map registers itself with
:func:`reference_map` on its layout function.

>>> m = load_map("bands")
>>> m.shape, m.cell_size, m.task.n_robots, len(m.task.goals[0])
((80, 80), 0.5, 8, 3)
>>> m.cell_of(np.array([[-20.0, -20.0], [19.9, 0.1]])).tolist()
[[0, 0], [40, 79]]
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from swarm.world.grid import dilate, erode
from swarm.world.task import Task
from swarm.world.terrain import (
    FEATURE_NAMES,
    RAISED_HEIGHT,
    TYPE_INDEX,
    TYPE_KP,
    sample_appearance,
)

CELL_SIZE = 0.5
SIZE_M = 40.0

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
    task: Task
    """Where robots start and which goals they visit (the limits are the run's)."""
    feature_names: tuple[str, ...] = FEATURE_NAMES
    seed: int = 0
    tours: bool = True
    """Whether the goals were drawn (one tour of the quarters per robot) rather than given."""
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

    def task_for(self, n: int) -> Task:
        """The task of a swarm of ``n`` robots (1..MAX_ROBOTS). The first ones have the map's own
        starts and goals; each robot beyond them starts beside one of those starts (in turn,
        ``_extra_start``) and tours the other quarters as its neighbour does, on goals of its
        own drawn from the map's seed and its index (given goals: its neighbour's)."""
        if not 1 <= n <= MAX_ROBOTS:
            raise ValueError(f"a map has tasks for 1 to {MAX_ROBOTS} robots, not {n}")
        base = self.task
        starts, goals = list(base.starts[:n]), list(base.goals[:n])
        spots = None
        for i in range(base.n_robots, n):
            k, j = divmod(i, base.n_robots)
            starts.append(_extra_start(base.starts[j], k))
            if not self.tours:
                goals.append(base.goals[j])
                continue
            if spots is None:
                cells = self.cell_of(np.array([st[:2] for st in base.starts]))
                spots = _goal_spots(flood_fill(self.traversable, cells), self.kp)
            rng = np.random.default_rng([self.seed, i])
            goals.append(_tour(rng, HOME_REGION[j % len(HOME_REGION)], spots))
        return dataclasses.replace(base, starts=tuple(starts), goals=tuple(goals))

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


def flood_fill(mask: np.ndarray, seeds: np.ndarray) -> np.ndarray:
    """Cells of ``mask`` 8-connected to any of the ``seeds`` (n, 2) cells, by repeated dilation."""
    reached = np.zeros_like(mask)
    seeds = np.asarray(seeds).reshape(-1, 2)
    reached[seeds[:, 0], seeds[:, 1]] = True
    reached &= mask
    while True:
        grown = dilate(reached) & mask
        if np.array_equal(grown, reached):
            return reached
        reached = grown


def traversable_mask(kp: np.ndarray) -> np.ndarray:
    """Cells the robot's centre can occupy: Kp > 0 here and in all 8 neighbours (robot margin)."""
    return erode(kp > 0)


# ---------------------------------------------------------------- terrain layouts

Layout = Callable[[np.random.Generator, int], np.ndarray]
"""A layout draws an n x n grid of terrain type indices from a generator."""


@dataclass(frozen=True)
class Reference:
    description: str
    layout: Layout
    seed: int


REFERENCE_MAPS: dict[str, Reference] = {}
"""The reference maps by name, in the order they registered."""


def reference_map(name: str, description: str, seed: int) -> Callable[[Layout], Layout]:
    """Register the decorated layout as the reference map ``name`` (built from ``seed``)."""

    def register(layout: Layout) -> Layout:
        if name in REFERENCE_MAPS:
            raise ValueError(f"map {name!r} is registered twice")
        REFERENCE_MAPS[name] = Reference(description, layout, seed)
        return layout

    return register


def _background(rng: np.random.Generator, n: int) -> np.ndarray:
    """Meadow with patches of gravel."""
    types = np.full((n, n), _T["meadow"])
    types[_smooth_noise(rng, (n, n), 3.0) > 0.9] = _T["gravel"]
    return types


def _pick(noise: np.ndarray, a: str, b: str) -> np.ndarray:
    """Type ``a`` where the noise is positive, else ``b``."""
    return np.where(noise > 0, _T[a], _T[b])


@reference_map("bands", "four bands of slow ground and walls across the map, with gaps", seed=11)
def _layout_bands(rng: np.random.Generator, n: int) -> np.ndarray:
    """Bands across the map (slow ground, a wall, slower and slow ground) each with a few gaps;
    the quarters then decide the kinds of slow ground, as for every layout."""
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


@reference_map("islands", "islands of slow ground and walls scattered over a meadow", seed=12)
def _layout_islands(rng: np.random.Generator, n: int) -> np.ndarray:
    """Islands of slow ground and walls scattered over a meadow."""
    types = _background(rng, n)
    blobs = _smooth_noise(rng, (n, n), 3.5)
    kind = _smooth_noise(rng, (n, n), 7.0)
    # six kinds of island, chosen by a coarser field split at its quantiles
    order = np.array([_T[k] for k in ("rock", "mud", "sand", "marsh", "scrub", "thicket")])
    edges = np.quantile(kind, np.linspace(0, 1, 7)[1:-1])
    island = blobs > 0.35
    types[island] = order[np.searchsorted(edges, kind)][island]
    return types


@reference_map("corridor", "a plain of slow ground crossed by one winding corridor of firm ground",
               seed=13)
def _layout_corridor(rng: np.random.Generator, n: int) -> np.ndarray:
    """A plain of slow ground with patches and outcrops, crossed by a winding firm corridor."""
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


# ---------------------------------------------------------------- regions, starts and goals

REGION_GROUND = (("mud",), ("marsh", "sand"), ("marsh",), ("mud", "scrub"))
"""The slow ground of each quarter of the map, in the order south-west, north-west, north-east,
south-east (clockwise): wherever a layout puts slow ground, the quarter decides which kind (of
two, patch by patch)."""
HOME_REGION = (0, 2, 1, 3, 0, 2, 1, 3)
"""The quarter each robot starts in: robots 0 and 1 in opposite corners, 2 and 3 in the others."""
N_ROBOTS = len(HOME_REGION)
"""Robots with a start and a moat of their own; robots N_ROBOTS and up start beside them."""
MAX_ROBOTS = 8 * N_ROBOTS
"""The most robots a map gives a task to (seven more on a ring around each start)."""
EXTRA_RING = 0.75  # m from a start: where the robots beside it start
HOME_GROUND = ("mud", "sand", "marsh", "scrub")
"""The ground of the moat around the starts of each quarter."""
PAD_RADIUS = 1.5
MOAT_WIDTH = 2.0
CLEAR_RADIUS = 6.0
"""Each start is a clear pad ringed by a moat of its quarter's home ground, which every robot
(oracle too) must cross to leave, in a clearing: each robot first meets, and learns, a ground of
its own, and the quarters' slow ground is what other robots learned first."""
_START_SPOTS = ((14.0, 14.0), (15.0, 6.0))  # |x|, |y| of a quarter's first and second start
_SIGNS = ((-1, -1), (-1, 1), (1, 1), (1, -1))  # (x, y) signs of the quarters, clockwise from SW


def _region(x: np.ndarray, y: np.ndarray, warp: tuple[np.ndarray, np.ndarray]) -> np.ndarray:
    """Quarter (0 SW, 1 NW, 2 NE, 3 SE) of each point, with borders bent by ``warp``."""
    east, north = (x + warp[0]) >= 0, (y + warp[1]) >= 0
    return np.where(east, np.where(north, 2, 3), np.where(north, 1, 0))


def _starts() -> list[tuple[float, float, float]]:
    """Eight starts, two a quarter (the first four one a quarter), each facing the map centre."""
    out = []
    for i, q in enumerate(HOME_REGION):
        sx, sy = _SIGNS[q]
        ax, ay = _START_SPOTS[i // 4]
        x, y = sx * ax, sy * ay
        out.append((x, y, float(np.arctan2(-y, -x))))
    return out


def _themed(rng: np.random.Generator, types: np.ndarray) -> np.ndarray:
    """The layout's slow ground turned into its quarter's kinds, and the starts' clearings."""
    n = types.shape[0]
    x, y = _grid(n)
    warp = (2.0 * _smooth_noise(rng, (n, n), 5.0), 2.0 * _smooth_noise(rng, (n, n), 5.0))
    region = _region(x, y, warp)
    mix = _smooth_noise(rng, (n, n), 2.0) > 0
    slow = (TYPE_KP[types] > 0) & (TYPE_KP[types] < 1)
    out = types.copy()
    for q, kinds in enumerate(REGION_GROUND):
        pick = _T[kinds[0]] if len(kinds) == 1 else np.where(mix, _T[kinds[0]], _T[kinds[1]])
        here = slow & (region == q)
        out[here] = np.broadcast_to(pick, types.shape)[here]
    starts = [(np.hypot(x - sx, y - sy), q) for (sx, sy, _), q in zip(_starts(), HOME_REGION)]
    for r, _ in starts:
        out[(r < CLEAR_RADIUS) & (TYPE_KP[out] < 1)] = _T["meadow"]
    for r, q in starts:
        out[r < PAD_RADIUS + MOAT_WIDTH] = _T[HOME_GROUND[q]]
    for r, _ in starts:
        out[r < PAD_RADIUS] = _T["meadow"]
    return out


def _goal_spots(reachable: np.ndarray, kp: np.ndarray) -> list[np.ndarray]:
    """Per quarter, the (x, y) of the cells a goal may be on: firm ground (else any) 3 m inside
    the quarter, reachable, away from the starts' clearings."""
    x, y = _grid(reachable.shape[0])
    margin = 3.0
    inside = (np.abs(x) > margin) & (np.abs(y) > margin) & (np.abs(x) < 18) & (np.abs(y) < 18)
    quarter = _region(x, y, (np.zeros_like(x), np.zeros_like(y)))
    away = np.ones_like(reachable)
    for sx, sy, _ in _starts():
        away &= np.hypot(x - sx, y - sy) > CLEAR_RADIUS + 1.0
    cells = []
    for q in range(len(_SIGNS)):
        region = inside & away & (quarter == q) & reachable
        cand = np.argwhere(region & (kp >= 1.0))
        cand = cand if len(cand) else np.argwhere(region)
        cells.append(np.stack([x[cand[:, 0], cand[:, 1]], y[cand[:, 0], cand[:, 1]]], axis=1))
    return cells


def _tour(
    rng: np.random.Generator, home: int, spots: list[np.ndarray]
) -> list[tuple[float, float]]:
    """Three goals, one in each quarter but ``home``, clockwise from it: robots that start in
    different quarters visit each quarter at different times, so what one robot learned first is
    ahead of another."""
    tour = []
    for step in range(1, len(_SIGNS)):
        cand = spots[(home + step) % 4]
        gx, gy = cand[rng.integers(len(cand))]
        tour.append((float(gx), float(gy)))
    return tour


def _goals(
    rng: np.random.Generator, reachable: np.ndarray, kp: np.ndarray
) -> list[list[tuple[float, float]]]:
    """A tour (:func:`_tour`) for each of the eight starts."""
    spots = _goal_spots(reachable, kp)
    return [_tour(rng, home, spots) for home in HOME_REGION]


def _extra_start(start: tuple[float, float, float], k: int) -> tuple[float, float, float]:
    """The k-th (1..7) start beside ``start``, on a ring around it inside its pad (robots do not
    meet in one world: each agent simulates only its own robot)."""
    angle = start[2] + 2.0 * np.pi * (k - 1) / 7
    return (start[0] + EXTRA_RING * float(np.cos(angle)),
            start[1] + EXTRA_RING * float(np.sin(angle)), start[2])


# ---------------------------------------------------------------- building


def _heights(types: np.ndarray) -> np.ndarray:
    """Cell heights (m): passable ground at 0, impassable ground raised (the world builds it as
    wall boxes of this height, not as heightfield relief)."""
    return np.where(TYPE_KP[types] == 0.0, RAISED_HEIGHT, 0.0)


def _build(name: str, description: str, layout: Layout, seed: int) -> Map:
    """A map from a layout: its slow ground by quarter, the starts' clearings, a rock border,
    generated starts and goals."""
    n = int(round(SIZE_M / CELL_SIZE))
    rng = np.random.default_rng(seed)
    types = _themed(rng, layout(rng, n).astype(np.int64))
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

    Starts default to the eight corner starts, goals to three per robot in the other quarters;
    both must lie on cells reachable from the starts.
    """
    rng = np.random.default_rng(seed) if rng is None else rng
    types = np.array(types, dtype=np.int64)
    rows, cols = types.shape
    types[[0, -1], :] = _T["rock"]
    types[:, [0, -1]] = _T["rock"]
    kp = TYPE_KP[types].astype(float)
    origin = (-cols * cell_size / 2, -rows * cell_size / 2)
    starts = _starts() if starts is None else [tuple(map(float, s)) for s in starts]
    traversable = traversable_mask(kp)
    start_xy = np.array([s[:2] for s in starts])
    start_cells = np.floor((start_xy - origin) / cell_size).astype(int)[:, ::-1]
    reachable = flood_fill(traversable, start_cells)
    tours = goals is None
    if tours:
        goals = _goals(rng, reachable, kp)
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
        task=Task(starts=tuple(starts), goals=tuple(tuple(g) for g in goals)),
        seed=seed,
        tours=tours,
        traversable=traversable,
    )


MAP_NAMES: tuple[str, ...] = tuple(REFERENCE_MAPS)
MAP_DESCRIPTIONS: dict[str, str] = {k: v.description for k, v in REFERENCE_MAPS.items()}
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
    if name in REFERENCE_MAPS:
        if name not in _cache:
            ref = REFERENCE_MAPS[name]
            _cache[name] = _build(name, ref.description, ref.layout, ref.seed)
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


def map_names(spec: str) -> list[str]:
    """The maps a name or a family names: ``random:A-B`` is random:A to random:B (inclusive);
    anything else is one name (checked by :func:`load_map` when loaded).

    >>> map_names("random:3-5"), map_names("bands")
    (['random:3', 'random:4', 'random:5'], ['bands'])
    """
    head, _, tail = spec.partition(":")
    lo, dash, hi = tail.partition("-")
    if head != "random" or not dash:
        return [spec]
    if not (lo.isdigit() and hi.isdigit() and int(lo) <= int(hi)):
        raise UnknownMapError(f"map family {spec!r}: expected random:A-B with 0 <= A <= B")
    return [f"random:{k}" for k in range(int(lo), int(hi) + 1)]
