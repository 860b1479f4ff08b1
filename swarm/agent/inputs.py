"""Checks of what a learner is given: feature matrices and labels, as clear ``ValueError``s."""

from __future__ import annotations

from typing import Any

import numpy as np

__all__ = ["check_label", "check_matrix", "encode_labels"]


def check_matrix(X: Any, n_features: int | None = None) -> np.ndarray:
    """``X`` as a finite 2-D float64 array, or a clear ``ValueError``."""
    try:
        X = np.asarray(X, dtype=np.float64)
    except (TypeError, ValueError) as exc:
        raise ValueError(f"features must be numeric: {exc}") from None
    if X.ndim == 1 and n_features is not None and X.shape[0] == n_features:
        X = X[None, :]
    if X.ndim != 2:
        raise ValueError(f"features must be a 2-D array (n_samples, n_features), got {X.shape}")
    if n_features is not None and X.shape[1] != n_features:
        raise ValueError(f"expected {n_features} feature columns, got {X.shape[1]}")
    if not np.isfinite(X).all():
        raise ValueError("features must be finite (found NaN or infinity)")
    return X


def check_label(label: Any) -> Any:
    """A label as a plain hashable int, float or str, or a clear ``ValueError``."""
    if isinstance(label, np.generic):
        label = label.item()
    if isinstance(label, bool):
        label = int(label)
    if isinstance(label, float) and not np.isfinite(label):
        raise ValueError(f"a float label must be finite, got {label!r}")
    if not isinstance(label, int | float | str):
        raise ValueError(f"labels must be int, float or str, got {type(label).__name__}")
    return label


def encode_labels(y: Any, classes: list | None = None) -> tuple[list, np.ndarray]:
    """Labels ``y`` as indices into ``classes`` (sorted unique labels when not given)."""
    known = _known_numbers(y, classes)
    if known is not None:
        return list(classes), known
    if isinstance(y, np.ndarray) and y.dtype.kind in "iuf" and y.ndim == 1:
        if y.dtype.kind == "f" and not np.isfinite(y).all():
            raise ValueError("float labels must be finite")
        uniq, inv = np.unique(y, return_inverse=True)
        found = [check_label(u) for u in uniq]
    else:
        if isinstance(y, np.ndarray) and y.ndim != 1:
            raise ValueError(f"labels must be 1-D, got shape {y.shape}")
        labels = [check_label(v) for v in y]
        found = sorted(set(labels), key=lambda v: (isinstance(v, str), v))
        pos = {v: i for i, v in enumerate(found)}
        inv = np.fromiter((pos[v] for v in labels), dtype=np.int64, count=len(labels))
    if classes is None:
        return found, inv.astype(np.int64)
    index = {v: i for i, v in enumerate(classes)}
    classes = list(classes)
    for v in found:
        if v not in index:
            index[v] = len(classes)
            classes.append(v)
    remap = np.array([index[v] for v in found], dtype=np.int64)
    return classes, remap[inv] if len(found) else inv.astype(np.int64)


def _known_numbers(y: Any, classes: list | None) -> np.ndarray | None:
    """The indices of numeric labels ``y`` if each equals one of a few numeric ``classes``
    (a learner's usual batch, where ``np.unique`` costs more than the learning of a row), else
    None: the general path then checks and adds them."""
    if (classes is None or not 0 < len(classes) <= 8 or not isinstance(y, np.ndarray)
            or y.ndim != 1 or y.dtype.kind not in "iuf"
            or not all(type(c) is int or type(c) is float for c in classes)):
        return None
    index = np.full(y.shape, -1, dtype=np.int64)
    for i, c in enumerate(classes):
        index[y == c] = i
    return index if (index >= 0).all() else None
