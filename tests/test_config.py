from __future__ import annotations

import pytest

from swarm import config


def test_defaults_round_trip_through_toml(tmp_path):
    sections = config.load(None)
    path = tmp_path / "swarm.toml"
    path.write_text(config.to_toml(sections))
    assert config.load(path) == sections


def test_file_values_and_forest_table(tmp_path):
    path = tmp_path / "swarm.toml"
    path.write_text('[agent]\nmap = "islands"\ntime_limit = 60\n[forest]\nn_trees = 32\n'
                    '[launch]\nrobots = 2\n')
    sections = config.load(path)
    assert sections["agent"].map == "islands"
    assert sections["agent"].time_limit == 60.0
    assert sections["agent"].forest == {"n_trees": 32}
    assert sections["launch"].robots == 2


@pytest.mark.parametrize("text, message", [
    ('[agent]\nmode = "x"\n', "agent.mode"),
    ('[agent]\ntime_limit = -1\n', "agent.time_limit: must be a positive number"),
    ('[agent]\ntime_limit = "soon"\n', "agent.time_limit: expected float"),
    ('[agent]\nrobot = 64\n', "agent.robot"),
    ('[agent]\npace = -1\n', "agent.pace"),
    ('[agent]\nspeed = 1\n', "unknown key 'speed'"),
    ('[launch]\nrobots = 0\n', "launch.robots"),
    ('[nonsense]\n', "unknown section [nonsense]"),
    ('[agent]\nseed = -1\n', "agent.seed: must be 0 or more, got -1"),
    ('[forest]\nk = "many"\n', "forest.k: must be an integer, got 'many'"),
    ('[forest]\nk = -3\n', "forest.k: must be >= 1, got -3"),
    ('[forest]\nn_trees = 12\n', "forest.k: must be < n_trees (12), got 15 (the robot's "
                                    "default k: set it in [forest] too)"),
    ('[forest]\ndepth = 3\n', "forest: unknown hyperparameter 'depth'"),
    ('[agent\n', "config file"),
    ('[agent]\ncomm_range = -2.0\n', "agent.comm_range: must be 0 or more metres"),
    ('[agent]\ncomm_range = nan\n', "agent.comm_range"),
    ('[agent]\nmessage_loss = 1.01\n', "agent.message_loss: must be in [0, 1]"),
    ('[agent]\nmessage_loss = "some"\n', "agent.message_loss: expected float"),
])
def test_bad_values_are_one_line(tmp_path, text, message):
    path = tmp_path / "bad.toml"
    path.write_text(text)
    with pytest.raises(config.ConfigError) as info:
        config.load(path)
    assert message in str(info.value)
    assert "\n" not in str(info.value)


def test_the_radio_is_unlimited_and_lossless_unless_set(tmp_path):
    assert config.load(None)["agent"].comm_range == float("inf")
    path = tmp_path / "radio.toml"
    path.write_text("[agent]\ncomm_range = 0\nmessage_loss = 1\n")
    agent = config.load(path)["agent"]
    assert (agent.comm_range, agent.message_loss) == (0.0, 1.0)


def test_replace_checks_and_ignores_none():
    cfg = config.AgentConfig()
    assert cfg.replace(seed=4, map=None).seed == 4
    with pytest.raises(config.ConfigError):
        cfg.replace(lag_bound=0)


def test_missing_file():
    with pytest.raises(config.ConfigError, match="does not exist"):
        config.load("/nonexistent/swarm.toml")
