"""The evolutionary forest's hyperparameters: each one's type and range, declared once.

The forest's constructor and the config loader (the ``[forest]`` table) both check values
against :data:`FOREST_PARAMS`, as scikit-learn's ``_parameter_constraints`` do, so that a bad
value is one line when the config loads and never a crash inside a robot's process.

>>> check_params({"k": 15, "n_trees": 30})
>>> check_params({"k": "many"})
Traceback (most recent call last):
...
swarm.agent.params.ParamError: k: must be an integer, got 'many'
>>> check_params({"k": 25}, defaults={"n_trees": 20}, prefix="forest.")
Traceback (most recent call last):
...
swarm.agent.params.ParamError: forest.k: must be < n_trees (20), got 25
"""

from __future__ import annotations

import inspect
import math
import numbers
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from typing import Any


class ParamError(ValueError):
    """A hyperparameter of the wrong type or out of range (``name``): one readable line."""

    def __init__(self, message: str, name: str = "") -> None:
        super().__init__(message)
        self.name = name


@dataclass(frozen=True)
class Param:
    """An integer or real hyperparameter within [low, high] (``open_low``: low excluded),
    strictly below the parameter named ``below`` if given, or ``None`` if ``optional``."""

    kind: type
    low: float | None = None
    high: float | None = None
    open_low: bool = False
    below: str | None = None
    optional: bool = False

    def problem(self, value: Any) -> str | None:
        """Why ``value`` does not fit, or None."""
        if value is None and self.optional:
            return None
        if self.kind is int and not _is_int(value):
            return f"must be an integer, got {value!r}"
        if self.kind is float and not (_is_real(value) and math.isfinite(value)):
            return f"must be a finite number, got {value!r}"
        low_ok = self.low is None or (value > self.low if self.open_low else value >= self.low)
        high_ok = self.high is None or value <= self.high
        if low_ok and high_ok:
            return None
        if self.high is None:
            return f"must be {'>' if self.open_low else '>='} {self.low:g}, got {value!r}"
        return (f"must be in {'(' if self.open_low else '['}{self.low:g}, {self.high:g}], "
                f"got {value!r}")


def _is_int(value: Any) -> bool:
    return isinstance(value, numbers.Integral) and not isinstance(value, bool)


def _is_real(value: Any) -> bool:
    return isinstance(value, numbers.Real) and not isinstance(value, bool)


#: every hyperparameter of :class:`~swarm.agent.forest.EvolutionaryForest` but its seed and
#: feature names (see the class's docstring for what each one does)
FOREST_PARAMS: dict[str, Param] = {
    "n_trees": Param(int, low=2),
    "k": Param(int, low=1, below="n_trees"),
    "reservoir_size": Param(int, low=2, high=2**31),  # the kernels' slot draws take 32 bits
    "feature_fraction": Param(float, low=0, high=1, open_low=True),
    "fitness_rate": Param(float, low=0, high=1, open_low=True),
    "fitness_init": Param(float, low=0, high=1),
    "recombination_period": Param(int, low=1),
    "n_parents": Param(int, low=1, below="n_trees"),
    "mutation_period": Param(int, low=1),
    "max_nodes": Param(int, low=1),
    "max_depth": Param(int, low=1),
    "min_samples_leaf": Param(int, low=1),
    "n_voters": Param(int, low=1, optional=True),
    "class_quorum": Param(float, low=0, high=1),
    "buffer_size": Param(int, low=0),
    "vote_radius": Param(float, low=0),
}


def check_params(values: Mapping[str, Any], defaults: Mapping[str, Any] | None = None,
                 prefix: str = "") -> None:
    """Refuse an unknown name or a value out of its type or range (``prefix`` starts the
    message, e.g. ``"forest."``); a bound on another parameter takes it from ``values``, else
    from ``defaults``."""
    unknown = sorted(set(values) - set(FOREST_PARAMS))
    if unknown:
        raise ParamError(f"{prefix.rstrip('.') or 'forest'}: unknown hyperparameter "
                         f"{unknown[0]!r} (known: {', '.join(FOREST_PARAMS)})")
    for name, value in values.items():
        problem = FOREST_PARAMS[name].problem(value)
        if problem:
            raise ParamError(f"{prefix}{name}: {problem}", name)
    merged = {**(defaults or {}), **values}
    for name, value in values.items():
        below = FOREST_PARAMS[name].below
        bound = merged.get(below) if below else None
        if value is not None and _is_int(bound) and not value < bound:
            raise ParamError(f"{prefix}{name}: must be < {below} ({bound}), got {value!r}", name)


def defaults_of(constructor: Callable[..., Any]) -> dict[str, Any]:
    """The default values of ``constructor``'s hyperparameters (those in the table)."""
    return {name: p.default for name, p in inspect.signature(constructor).parameters.items()
            if name in FOREST_PARAMS and p.default is not inspect.Parameter.empty}
