"""The shipped zenoh configs load, and command-line endpoints combine with them as documented
(the file is the base; the mode and non-empty listen/connect given are set over it)."""

from __future__ import annotations

import json
from pathlib import Path

import zenoh

from swarm.cli import _file_mode
from swarm.exchange.config import MeshConfig
from swarm.exchange.router import router_config

ZENOH = Path(__file__).resolve().parents[2] / "deploy" / "zenoh"


def _get(conf: zenoh.Config, path: str):
    return json.loads(conf.get_json(path))


def test_router_config_and_listen_override():
    conf = router_config(config_file=str(ZENOH / "router.json5"))
    assert _get(conf, "mode") == "router"
    assert _get(conf, "listen/endpoints") == ["tls/0.0.0.0:7447"]
    assert _get(conf, "access_control/enabled") is True
    assert _get(conf, "transport/link/tx/lease") == 1000
    conf = router_config(["tls/192.0.2.1:7447"], str(ZENOH / "router.json5"))
    assert _get(conf, "listen/endpoints") == ["tls/192.0.2.1:7447"]
    assert _get(conf, "transport/auth/usrpwd/dictionary_file").endswith("credentials.txt")


def test_agent_configs_mode_from_file_and_connect_override():
    assert _file_mode(str(ZENOH / "client.json5")) == "client"
    assert _file_mode(str(ZENOH / "peer.json5")) == "peer"
    assert _file_mode(None) == "peer"
    client = MeshConfig(swarm_id="lab", agent_id="r0", mode="client",
                        config_file=str(ZENOH / "client.json5")).to_zenoh()
    assert _get(client, "connect/endpoints") == ["tls/10.77.0.1:7447"]
    assert _get(client, "transport/link/tx/lease") == 1000
    client = MeshConfig(swarm_id="lab", agent_id="r0", mode="client", connect="tls/192.0.2.1:7447",
                        config_file=str(ZENOH / "client.json5")).to_zenoh()
    assert _get(client, "connect/endpoints") == ["tls/192.0.2.1:7447"]
    assert _get(client, "transport/auth/usrpwd/user") == "robot"
    peer = MeshConfig(swarm_id="lab", agent_id="r0", listen="tls/192.0.2.2:7450",
                      config_file=str(ZENOH / "peer.json5")).to_zenoh()
    assert _get(peer, "mode") == "peer"
    assert _get(peer, "listen/endpoints") == ["tls/192.0.2.2:7450"]


def test_every_shipped_config_turns_zenohs_shared_memory_off():
    for name in ("router", "client", "peer"):
        conf = zenoh.Config.from_file(str(ZENOH / f"{name}.json5"))
        assert _get(conf, "transport/shared_memory/enabled") is False, name
