"""The one place outside the world that reads true passability: the oracle's plan and the score.

Nothing here decides anything for a learning robot: ``oracle_costs`` is only for ``oracle`` mode,
``belief_accuracy`` only scores a belief against the truth for the results.
"""

from __future__ import annotations

import numpy as np


def oracle_costs(world_map) -> np.ndarray:
    """Crossing time of every cell at its true passability (inf where Kp = 0)."""
    kp = np.asarray(world_map.kp, dtype=float)
    with np.errstate(divide="ignore"):
        return np.where(kp > 0, 1.0 / np.maximum(kp, 1e-12), np.inf)


def belief_accuracy(world_map, believed_kp: np.ndarray) -> float:
    """Fraction of cells whose believed passability class is the true one."""
    return float(np.mean(np.isclose(believed_kp, np.asarray(world_map.kp))))
