"""The forest as a ``river.base.Classifier``, for river's pipelines and evaluators.

river is an optional extra, never a dependency of the agent: it is imported when
``RiverForest`` is first asked for (``from swarm.agent.river_adapter import RiverForest``), then
``preprocessing.StandardScaler() | RiverForest(seed=1)`` works in ``evaluate.progressive_val_score``
like any river classifier (tests/agent/test_river_adapter.py runs river's estimator checks on it).
"""

from __future__ import annotations

from typing import Any

__all__ = ["RiverForest"]  # noqa: F822 - defined on first use (module __getattr__)


def _define() -> type:
    from river import base

    from swarm.agent.forest import EvolutionaryForest

    class RiverForest(base.Classifier):
        """:class:`~swarm.agent.forest.EvolutionaryForest` (``params``: its keywords) for river."""

        def __init__(self, seed: int = 0, params: dict[str, Any] | None = None):
            self.seed = seed
            self.params = params
            self._forest = EvolutionaryForest(seed=seed, **(params or {}))

        @property
        def _multiclass(self) -> bool:
            return True

        def learn_one(self, x: dict, y: Any) -> RiverForest:
            self._forest.learn_one(x, y)
            return self

        def predict_proba_one(self, x: dict) -> dict[Any, float]:
            return self._forest.predict_proba_one(x)

        @classmethod
        def _unit_test_params(cls):
            yield {"params": {"n_trees": 6, "k": 2, "reservoir_size": 64}}

    RiverForest.__qualname__ = "RiverForest"  # pickled as this module's RiverForest
    return RiverForest


def __getattr__(name: str) -> Any:
    if name != "RiverForest":
        raise AttributeError(name)
    try:
        cls = _define()
    except ImportError as exc:
        raise ImportError(f"RiverForest needs river (pip install -e '.[bench]'): {exc}") from None
    globals()["RiverForest"] = cls
    return cls
