"""``SWARM_REQUIRE_NETNS=1`` (set by .ci/run) turns the multi-host tests' skip into a failure."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest

HERE = Path(__file__).parent


@pytest.mark.parametrize("required, code, says", [("0", 0, "1 skipped"),
                                                  ("1", 1, "SWARM_REQUIRE_NETNS=1 but needs")])
def test_a_machine_without_netns_skips_unless_they_are_required(tmp_path, required, code, says):
    # a PATH without `ip` (nor anything else): the testbed cannot be made here
    env = {**os.environ, "PATH": str(tmp_path), "SWARM_REQUIRE_NETNS": required}
    done = subprocess.run([sys.executable, "-m", "pytest", "-q", "-p", "no:cacheprovider",
                           "-rfs", str(HERE / "test_multihost.py"), "-k", "strangers"],
                          cwd=HERE.parents[1], env=env, capture_output=True, text=True,
                          timeout=120)
    assert done.returncode == code, done.stdout[-2000:]
    assert says in done.stdout
