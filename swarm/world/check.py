"""Conformance checks for maps and worlds (run by the tests over every map), and overlap measures.

``check_map(m)`` and ``check_world(w)`` raise AssertionError with a reason when something a user of
the map or world relies on does not hold.
"""

from __future__ import annotations

import numpy as np

from swarm.world.grid import MOVES, path_cost
from swarm.world.maps import MAX_ROBOTS, N_ROBOTS, Map, flood_fill, from_types
from swarm.world.terrain import KP_CLASSES, LOOK_NOISE, TYPE_INDEX, TYPE_KP, look

# ---------------------------------------------------------------- small test maps

PASSABLE = ["meadow", "gravel", "sand", "scrub", "mud", "marsh"]


def patch_map(name: str, rows: int = 40, cols: int = 40):
    """A walled map of one terrain type, a start near the -y edge facing +y."""
    types = np.full((rows, cols), TYPE_INDEX[name])
    y0 = -rows * 0.25 + 2.0
    return from_types(f"patch-{name}", types, starts=[(0.0, y0, np.pi / 2)], goals=[[(0.0, 0.0)]])


def stripes_map():
    """Stripes, 5 cells deep, of every passable type in turn, across the whole map."""
    types = np.zeros((80, 40), dtype=int)
    rows = np.arange(80)
    types[:] = np.array([TYPE_INDEX[PASSABLE[i]] for i in [0, 4, 2, 1, 5, 3]])[(rows // 5) % 6][
        :, None
    ]
    return from_types(
        "stripes",
        types,
        starts=[(0.0, -18.0, np.pi / 2), (-4.0, -18.0, np.pi / 2 + 0.25)],
        goals=[[(0.0, 15.0)], [(0.0, 15.0)]],
    )


def check_map(m: Map) -> None:
    """Shapes, dtypes, value ranges, and reachability of every goal from its robot's start."""
    rows, cols = m.shape
    assert m.types.shape == m.kp.shape == m.height.shape == (rows, cols)
    assert m.appearance.shape == (rows, cols, len(m.feature_names))
    assert m.appearance.dtype == np.float32
    assert np.issubdtype(m.types.dtype, np.integer)
    assert set(np.unique(m.kp)).issubset(KP_CLASSES), "kp values outside KP_CLASSES"
    assert np.array_equal(m.kp, TYPE_KP[m.types]), "kp disagrees with the terrain types"
    assert np.all(np.isfinite(m.height)) and np.all(np.isfinite(m.appearance))
    assert np.all(m.kp[[0, -1], :] == 0) and np.all(m.kp[:, [0, -1]] == 0), "map is not walled"
    assert len(m.task.starts) == N_ROBOTS and len(m.task.goals) == N_ROBOTS
    task = m.task_for(MAX_ROBOTS)
    start_cells = m.cell_of(np.array([s[:2] for s in task.starts]))
    assert np.all(m.traversable[start_cells[:, 0], start_cells[:, 1]]), "a start is not clear"
    reach = flood_fill(m.traversable, start_cells[:N_ROBOTS])
    for i, (start, goals) in enumerate(zip(start_cells, task.goals, strict=True)):
        assert len(goals) >= 1
        assert reach[tuple(start)], f"robot {i}: its start is cut off"
        gc = m.cell_of(np.array(goals))
        assert np.all(m.in_bounds(gc))
        assert np.all(reach[gc[:, 0], gc[:, 1]]), f"robot {i}: a goal is unreachable"
    # the cell geometry is self-consistent
    r, c = np.meshgrid(np.arange(rows), np.arange(cols), indexing="ij")
    assert np.array_equal(m.cell_of(m.cell_center(r, c)), np.stack([r, c], axis=-1))


def check_world(world, seconds: float = 2.0) -> None:
    """Reset gives the start; driving forward moves forward on finite state; time advances."""
    obs = world.reset()
    x, y, yaw = world.start
    assert abs(obs.x - x) < 0.05 and abs(obs.y - y) < 0.05, "reset did not place the robot"
    assert obs.time == 0.0
    for _ in range(int(round(seconds / world.control_period))):
        obs = world.step((0.5, 0.5))
    assert abs(obs.time - seconds) < 1e-6
    assert all(np.isfinite([obs.x, obs.y, obs.yaw, obs.speed]))
    moved = (obs.x - x) * np.cos(yaw) + (obs.y - y) * np.sin(yaw)
    assert moved > 0.2 * seconds * 0.5, f"robot moved only {moved:.2f} m forward"
    f = world.features(np.array([obs.cell]))
    assert f.shape == (1, len(world.map.feature_names))


# ---------------------------------------------------------------- overlap of appearances


def overlap_sample(
    maps: list[Map], n_per_class: int, seed: int, noise: float = LOOK_NOISE
) -> tuple[np.ndarray, np.ndarray]:
    """A class-balanced sample of noisy cell looks (X, y) drawn from the cells of ``maps``."""
    rng = np.random.default_rng(seed)
    app = np.concatenate([m.appearance.reshape(-1, m.appearance.shape[-1]) for m in maps])
    kp = np.concatenate([m.kp.ravel() for m in maps])
    # border walls are not terrain anyone looks at twice; keep them but they are all rock
    idx = np.concatenate(
        [rng.choice(np.flatnonzero(kp == k), n_per_class, replace=True) for k in KP_CLASSES]
    )
    rng.shuffle(idx)
    return look(app[idx], rng, noise), kp[idx]


def single_feature_accuracy(
    X: np.ndarray, y: np.ndarray, X_test: np.ndarray, y_test: np.ndarray, bins: int = 64
) -> np.ndarray:
    """Test accuracy, per feature, of the best rule that looks at that feature alone.

    The rule cuts the feature at ``bins`` training quantiles and predicts each interval's majority
    class: every threshold rule on one feature with up to ``bins`` intervals does no better.
    """
    classes = np.unique(y)
    out = np.empty(X.shape[1])
    for f in range(X.shape[1]):
        edges = np.unique(np.quantile(X[:, f], np.linspace(0, 1, bins + 1)[1:-1]))
        b, bt = np.searchsorted(edges, X[:, f]), np.searchsorted(edges, X_test[:, f])
        counts = np.zeros((len(edges) + 1, len(classes)))
        np.add.at(counts, (b, np.searchsorted(classes, y)), 1)
        out[f] = np.mean(classes[counts.argmax(1)][bt] == y_test)
    return out


def stump_accuracy(X: np.ndarray, y: np.ndarray, X_test: np.ndarray, y_test: np.ndarray) -> float:
    """Test accuracy of the best single threshold on a single feature (two leaves)."""
    classes = np.unique(y)
    best, best_rule = -1.0, None
    for f in range(X.shape[1]):
        for t in np.quantile(X[:, f], np.linspace(0.02, 0.98, 49)):
            left = y[X[:, f] <= t]
            right = y[X[:, f] > t]
            if len(left) == 0 or len(right) == 0:
                continue
            cl = classes[np.argmax([np.sum(left == c) for c in classes])]
            cr = classes[np.argmax([np.sum(right == c) for c in classes])]
            acc = (np.sum(left == cl) + np.sum(right == cr)) / len(y)
            if acc > best:
                best, best_rule = acc, (f, t, cl, cr)
    f, t, cl, cr = best_rule
    return float(np.mean(np.where(X_test[:, f] <= t, cl, cr) == y_test))


# ---------------------------------------------------------------- does knowing Kp pay off?

def time_to_goal(m: Map, kp: np.ndarray, goal: tuple[int, int], speed: float = 1.0) -> np.ndarray:
    """Least crossing time (s) from every traversable cell to ``goal`` over 8-connected moves, when
    ground of passability ``kp`` is crossed at ``kp * speed`` (inf where unreachable)."""
    rows, cols = m.shape
    ok = m.traversable
    slow = np.where(ok, 1.0 / np.maximum(kp, 1e-9), np.inf) * m.cell_size / speed
    t = np.full((rows, cols), np.inf)
    t[goal] = 0.0
    pad = np.full((rows + 2, cols + 2), np.inf)
    spad = np.full((rows + 2, cols + 2), np.inf)
    spad[1:-1, 1:-1] = slow
    while True:
        pad[1:-1, 1:-1] = t
        new = t.copy()
        for dr, dc, length in MOVES:  # the step cost of swarm.world.grid.path_cost
            nb = pad[1 + dr : 1 + dr + rows, 1 + dc : 1 + dc + cols]
            nslow = spad[1 + dr : 1 + dr + rows, 1 + dc : 1 + dc + cols]
            new = np.minimum(new, nb + length * 0.5 * (slow + nslow))
        new[~ok] = np.inf
        if np.array_equal(new, t):
            return t
        t = new


def _descend(field: np.ndarray, start: tuple[int, int]) -> list[tuple[int, int]]:
    """Cells of the steepest descent of ``field`` from ``start`` to its zero."""
    path, cell = [start], start
    rows, cols = field.shape
    while field[cell] > 0:
        r, c = cell
        nbs = [(r + dr, c + dc) for dr, dc, _ in MOVES if 0 <= r + dr < rows and 0 <= c + dc < cols]
        cell = min(nbs, key=lambda rc: field[rc])
        path.append(cell)
    return path


def _path_time(m: Map, path: list[tuple[int, int]]) -> float:
    with np.errstate(divide="ignore"):
        return float(path_cost(1.0 / m.kp, path)) * m.cell_size


def knowledge_payoff(m: Map) -> tuple[float, float]:
    """Total time (s at 1 m/s) for all robots to visit their goals, (blind, oracle).

    Oracle plans on the true Kp; blind plans as if all ground were Kp 1 (knowing only the walls,
    which is generous to it) and pays the true crossing times of the path it chose.
    """
    blind = oracle = 0.0
    flat = np.ones(m.shape)
    for start, goals in zip(m.task.starts, m.task.goals, strict=True):
        cell = tuple(int(v) for v in m.cell_of(np.array(start[:2])))
        for g in goals:
            gc = tuple(int(v) for v in m.cell_of(np.array(g)))
            oracle += float(time_to_goal(m, m.kp, gc)[cell])
            blind += _path_time(m, _descend(time_to_goal(m, flat, gc), cell))
            cell = gc
    return blind, oracle


# ---------------------------------------------------------------- walls

WALL_NORMALS = ((1, 0), (-1, 0), (0, 1), (0, -1))
"""(dr, dc) steps from the free side into a wall: faces facing -y, +y, -x, +x."""


def wall_faces(m: Map, half: int = 3, depth: int = 3) -> list[tuple[int, int, int, int]]:
    """Straight faces of interior Kp = 0 walls, at most one per direction: ``(row, col, dr, dc)``
    with (row, col) the middle wall cell of a face ``2 * half + 1`` cells long and ``(dr, dc)`` the
    step from the free side into the wall; the ``depth`` cells in front of the face are passable.
    The map's rock border is left out (first found in row-major order)."""
    kp = m.kp
    rows, cols = kp.shape
    wall = kp == 0
    faces = []
    for dr, dc in WALL_NORMALS:
        ok = wall.copy()
        for s in range(-half, half + 1):
            along = np.roll(wall, (-s, 0) if dc else (0, -s), axis=(0, 1))
            ok &= along
            for d in range(1, depth + 1):
                free = np.roll(~wall, (-s * abs(dc) + d * dr, -s * abs(dr) + d * dc), axis=(0, 1))
                ok &= free
        # rolling wraps around: keep only cells whose whole face and front lie on the map
        m_ = half + depth + 1
        ok[:m_, :] = ok[-m_:, :] = ok[:, :m_] = ok[:, -m_:] = False
        hits = np.argwhere(ok)
        if len(hits):
            r, c = hits[len(hits) // 2]
            faces.append((int(r), int(c), dr, dc))
    return faces
