"""The `swarm` command's own behaviour: bad input is one line and exit code 2; config show."""

from __future__ import annotations

import tomllib

import pytest

from swarm.cli import main


@pytest.mark.parametrize("argv, says", [
    (["launch", "--seed", "x"], "argument --seed: invalid int value"),
    (["nonsense"], "invalid choice: 'nonsense'"),
    (["agent", "--mode", "psychic"], "agent.mode: 'psychic' is not one of"),
    (["launch", "--map", "atlantis"], "unknown map 'atlantis'"),
    (["launch", "-n", "65"], "launch.robots: must be 1..64"),
    (["config", "show", "--time-limit", "-5"], "agent.time_limit: must be a positive number"),
    (["experiment", "--robots", "2,x"], "--robots: expected comma-separated integers"),
    (["experiment", "--modes", "solo,psychic"], "unknown mode 'psychic'"),
    (["experiment", "--trials", "0"], "--trials and --reference-trials must be >= 1"),
    (["experiment", "--maps", "random:5-2"], "map family 'random:5-2'"),
    (["experiment", "--maps", "random:0-2,atlantis"], "unknown map 'atlantis'"),
    (["config", "show", "--config", "/nonexistent.toml"], "does not exist"),
    (["agent", "--mode", "exchange"], "exchange mode needs --key and --roster"),
    (["agent", "--key", "/nonexistent.key", "--roster", "/nonexistent.json"],
     "cannot read key file /nonexistent.key"),
    (["launch", "--keys", "/nonexistent-keys"], "--keys: no roster.json in /nonexistent-keys"),
])
def test_bad_input_is_one_line(capsys, argv, says):
    with pytest.raises(SystemExit) as exit_info:
        code = main(argv)
        raise SystemExit(code)
    assert exit_info.value.code == 2
    err = capsys.readouterr().err
    assert says in err
    assert err.count("\n") == 1 and "Traceback" not in err


def test_config_show_prints_the_effective_config_as_toml(capsys, tmp_path):
    path = tmp_path / "swarm.toml"
    path.write_text('[agent]\nmap = "islands"\n[forest]\nn_trees = 32\n')
    assert main(["config", "show", "--config", str(path), "--seed", "7"]) == 0
    shown = tomllib.loads(capsys.readouterr().out)
    assert shown["agent"]["map"] == "islands" and shown["agent"]["seed"] == 7
    assert shown["forest"] == {"n_trees": 32}
    assert shown["launch"]["robots"] == 3


def test_keys_makes_a_roster_for_every_host_and_a_private_key_per_robot(capsys, tmp_path):
    from swarm.exchange.credentials import Identity, Roster

    assert main(["keys", "--ids", "robot0,robot1,spare", "--out", str(tmp_path / "k")]) == 0
    assert "roster.json" in capsys.readouterr().out
    roster = Roster.load(tmp_path / "k" / "roster.json")
    for agent in ("robot0", "robot1", "spare"):
        path = tmp_path / "k" / f"{agent}.key"
        key = Identity.load(path)
        assert path.stat().st_mode & 0o777 == 0o600 and key.agent_id == agent
        assert roster.verify(agent, key.sign(b"m"), b"m")
        assert not roster.verify(agent, key.sign(b"m"), b"other")
    (tmp_path / "k" / "spare.key").write_text('{"id": "spare", "private_key": "00"}')
    with pytest.raises(SystemExit) as exit_info:
        raise SystemExit(main(["agent", "--key", str(tmp_path / "k" / "spare.key"),
                               "--roster", str(tmp_path / "k" / "roster.json")]))
    assert exit_info.value.code == 2 and "not an Ed25519 key" in capsys.readouterr().err
