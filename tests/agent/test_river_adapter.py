"""River's own estimator checks on the forest's river adapter (skipped without river)."""

from __future__ import annotations

import pytest

pytest.importorskip("river", reason="river is not installed (pip install -e '.[test]')")
pytest.importorskip("sklearn", reason="river's checks load scikit-learn's datasets")

from river import datasets, evaluate, metrics, preprocessing  # noqa: E402
from river.checks import yield_checks  # noqa: E402

from swarm.agent.river_adapter import RiverForest  # noqa: E402


def _cases():
    for params in RiverForest._unit_test_params():
        model = RiverForest(**params)
        for check in yield_checks(model):
            if check.__name__ in model._unit_test_skips():
                continue
            dataset = getattr(check, "keywords", {}).get("dataset")
            name = check.__name__ + (f"[{type(dataset).__name__}]" if dataset is not None else "")
            yield pytest.param(model, check, id=f"{model}:{name}")


@pytest.mark.parametrize("model, check", list(_cases()))
def test_river_check(model, check):
    check(model.clone())


def test_in_a_pipeline_and_an_evaluator():
    """Scaled features through ``|`` and a progressive evaluation, as a river user runs it."""
    model = preprocessing.StandardScaler() | RiverForest(seed=1)
    score = evaluate.progressive_val_score(datasets.Phishing(), model, metrics.Accuracy())
    assert score.get() > 0.8
