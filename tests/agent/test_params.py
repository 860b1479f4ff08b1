"""The forest's hyperparameter table: it names every constructor keyword, and the constructor and
the config loader refuse the same values with the same line."""

from __future__ import annotations

import inspect

import pytest

from swarm.agent.forest import EvolutionaryForest
from swarm.agent.params import FOREST_PARAMS, ParamError, check_params, defaults_of
from swarm.config import ROBOT_FOREST, AgentConfig, ConfigError


def test_the_table_is_the_constructor():
    keywords = set(inspect.signature(EvolutionaryForest).parameters) - {"seed", "feature_names"}
    assert set(FOREST_PARAMS) == keywords
    defaults = defaults_of(EvolutionaryForest)
    check_params(defaults)                       # the defaults are in range
    check_params(ROBOT_FOREST, defaults=defaults)
    assert set(defaults) == keywords


BAD = [
    ({"k": "many"}, "k: must be an integer, got 'many'"),
    ({"k": -3}, "k: must be >= 1, got -3"),
    ({"k": 2.5}, "k: must be an integer, got 2.5"),
    ({"k": True}, "k: must be an integer, got True"),
    ({"n_trees": 4, "k": 4}, "k: must be < n_trees (4), got 4"),
    ({"n_trees": 1}, "n_trees: must be >= 2, got 1"),
    ({"n_parents": 20}, "n_parents: must be < n_trees (20), got 20"),
    ({"feature_fraction": 0.0}, "feature_fraction: must be in (0, 1], got 0.0"),
    ({"fitness_rate": float("nan")}, "fitness_rate: must be a finite number, got nan"),
    ({"class_quorum": -0.1}, "class_quorum: must be in [0, 1], got -0.1"),
    ({"mutation_period": 0}, "mutation_period: must be >= 1, got 0"),
    ({"buffer_size": -1}, "buffer_size: must be >= 0, got -1"),
    ({"n_voters": 0}, "n_voters: must be >= 1, got 0"),
]


@pytest.mark.parametrize("values, says", BAD)
def test_constructor_and_config_refuse_alike(values, says):
    with pytest.raises(ParamError) as by_forest:
        EvolutionaryForest(seed=0, **values)
    assert str(by_forest.value) == says
    with pytest.raises(ConfigError) as by_config:
        AgentConfig.from_dict({"forest": {**ROBOT_FOREST, **values}})
    assert str(by_config.value) == "forest." + says


def test_good_values_pass_both():
    values = {"n_trees": 30, "k": 12, "n_voters": None, "feature_fraction": 1, "buffer_size": 0}
    assert EvolutionaryForest(seed=0, **values).get_params()["k"] == 12
    assert AgentConfig.from_dict({"forest": values}).forest_params()["n_trees"] == 30
