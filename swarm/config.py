"""Run configuration: frozen dataclasses read from TOML and overridden from the command line.

A config file has one table per section, named as the dataclasses' ``section``:

    [agent]
    map = "islands"
    time_limit = 900.0

    [forest]
    n_trees = 30

>>> cfg = AgentConfig.from_dict({"map": "bands", "seed": 3})
>>> cfg.seed, cfg.mode
(3, 'exchange')
>>> AgentConfig.from_dict({"mode": "psychic"})
Traceback (most recent call last):
...
swarm.config.ConfigError: agent.mode: 'psychic' is not one of blind, solo, exchange, oracle
"""

from __future__ import annotations

import dataclasses
import math
import tomllib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, ClassVar


@dataclass(frozen=True)
class Mode:
    """How a robot of a run decides: whether it learns, shares what it learned, or plans on the
    truth (the two references of the experiment do neither of the first two)."""

    name: str
    learns: bool
    shares: bool
    oracle: bool
    about: str


MODE_LIST = (
    Mode("blind", False, False, False, "no learning: plans as if every cell were passable, "
         "remembering only where it got stuck"),
    Mode("solo", True, False, False, "learns, shares nothing"),
    Mode("exchange", True, True, False, "learns and shares its fittest trees"),
    Mode("oracle", False, False, True, "plans on the true passability: the best any learner "
         "could do"),
)
MODES = tuple(m.name for m in MODE_LIST)
MAX_ROBOTS = 64  # swarm.world.maps.MAX_ROBOTS: checked to agree by tests/world
MODE = {m.name: m for m in MODE_LIST}
PLANNERS = ("astar",)  # swarm.agent.planner.PLANNERS: checked to agree by tests/agent
LEARNING = tuple(m.name for m in MODE_LIST if m.learns)  # robots that learn (and keep a checkpoint)


class ConfigError(ValueError):
    """A bad config value or file: the message is one readable line."""


class _Section:
    """Shared loading and checking of a config section."""

    section: ClassVar[str]
    choices: ClassVar[dict[str, tuple]] = {}
    positive: ClassVar[tuple[str, ...]] = ()

    @classmethod
    def from_dict(cls, values: dict[str, Any]) -> Any:
        known = {f.name: f for f in dataclasses.fields(cls)}
        unknown = sorted(set(values) - set(known))
        if unknown:
            raise ConfigError(f"{cls.section}: unknown key {unknown[0]!r} "
                              f"(known: {', '.join(known)})")
        typed = {name: _coerce(cls.section, name, known[name], value)
                 for name, value in values.items()}
        cfg = cls(**typed)
        cfg.check()
        return cfg

    def replace(self, **changes: Any) -> Any:
        """A copy with ``changes`` applied and checked (``None`` values are ignored)."""
        merged = {**self.to_dict(), **{k: v for k, v in changes.items() if v is not None}}
        return type(self).from_dict(merged)

    def to_dict(self) -> dict[str, Any]:
        return dataclasses.asdict(self)

    def check(self) -> None:
        for name, allowed in self.choices.items():
            value = getattr(self, name)
            if value not in allowed:
                raise ConfigError(f"{self.section}.{name}: {value!r} is not one of "
                                  f"{', '.join(map(str, allowed))}")
        for name in self.positive:
            value = getattr(self, name)
            if not (isinstance(value, int | float) and math.isfinite(value) and value > 0):
                raise ConfigError(f"{self.section}.{name}: must be a positive number, "
                                  f"got {value!r}")


def _coerce(section: str, name: str, spec: dataclasses.Field, value: Any) -> Any:
    kind = spec.type if isinstance(spec.type, str) else spec.type.__name__
    try:
        if kind == "float" and isinstance(value, int | float | str) and not isinstance(value, bool):
            return float(value)
        if kind == "int" and not isinstance(value, bool | float):
            return int(value)
        if kind == "str" and isinstance(value, str):
            return value
        if kind == "bool" and isinstance(value, bool):
            return value
        if kind.startswith("dict") and isinstance(value, dict):
            return dict(value)
    except (TypeError, ValueError):
        pass
    raise ConfigError(f"{section}.{name}: expected {kind}, got {value!r}")


#: the forest a robot learns with where ``[forest]`` says nothing: a robot labels a cell or two a
#: second, so every tree gets most samples and grows at each one, on all features, down to
#: three-sample leaves; the two fittest make a child every 10 samples (so that the samples S_i
#: that adopted trees brought spread through the population); a class known to few voters (a
#: peer's adopted trees) counts in proportion; once a peer's trees vote, trees speak where
#: their origin has met ground like the cell (vote_radius: docs/results/nearness-by-origin)
ROBOT_FOREST = {"k": 15, "mutation_period": 1, "min_samples_leaf": 3, "feature_fraction": 1.0,
                "class_quorum": 0.5, "recombination_period": 10, "vote_radius": 0.05}


@dataclass(frozen=True)
class AgentConfig(_Section):
    """One robot's run: which map and robot, how it learns and shares, and its limits."""

    section: ClassVar[str] = "agent"
    choices: ClassVar[dict[str, tuple]] = {"mode": MODES, "planner": PLANNERS}
    positive: ClassVar[tuple[str, ...]] = (
        "time_limit", "share_period", "lag_bound", "replan_period", "checkpoint_period",
        "telemetry_period", "goal_radius", "cruise_speed", "share_trees", "switch_gain",
        "replan_change", "off_path", "surprise_period", "clock_period", "peer_grace",
        "startup_wait", "progress_period", "forest_log_period", "risk_penalty", "blocked_above",
        "trust_threshold", "trust_radius", "bump_samples",
    )

    map: str = "bands"
    robot: int = 0
    mode: str = "exchange"
    seed: int = 0
    time_limit: float = 900.0          # sim seconds before the run ends unfinished
    cruise_speed: float = 1.0          # commanded wheel speed, m/s (clipped to the robot's limit)
    goal_radius: float = 0.8           # a goal counts as reached within this distance, m
    replan_period: float = 2.0         # sim seconds between belief refreshes and replans
    share_period: float = 2.0          # sim seconds between tree bundles sent (exchange mode)
    share_trees: int = 1               # how many of its own fittest trees go in a bundle
    # whose trees it takes (swarm.agent.reputation; trust_proof 0: every origin's, each tree
    # judged where it may never have been by the forest's two sample tests)
    trust_proof: int = 5               # own samples an origin's claims must meet (witnesses)
    trust_threshold: float = 0.6       # share of them at which its latest claim must agree
    trust_radius: float = 0.15         # how near a look one measured a sample must lie to count
    lag_bound: float = 2.0             # never run more sim seconds ahead of the slowest live peer
    checkpoint_period: float = 5.0     # sim seconds between a robot's checkpoints (--resume)
    telemetry_period: float = 0.5      # sim seconds between rerun logs
    planner: str = "astar"             # how paths are planned (swarm.agent.planner.PLANNERS)
    # how a robot plans on its belief
    risk_penalty: float = 20.0         # crossing cost added per unit of the chance a cell is a wall
    blocked_above: float = 0.5         # a cell more likely a wall than this is one
    wall_clearance: float = 3.0        # extra cost of a cell that touches a wall
    bump_samples: int = 1              # looks at a wall its bumper felt that it learns (Kp 0)
    replan_change: float = 0.002       # share of cells whose cost changed by half that forces one
    switch_gain: float = 0.2           # a changed belief swaps the path only for one this cheaper
    off_path: float = 1.5              # metres off the planned path that force a replan
    surprise_period: float = 0.5       # sim s between belief refreshes forced by surprises
    # keeping in step with peers (docs/wire.md, Lockstep): a bundle is a tick too, so with
    # clock_period = share_period a robot that shares sends no clock message at all
    clock_period: float = 2.0          # sim seconds between clock ticks sent to peers
    pose_period: float = 0.0           # sim s between poses sent to peers (0: none; no robot
    #                                    acts on them, they are for watchers outside the swarm)
    startup_wait: float = 60.0         # wall seconds to wait for the expected peers to appear
    peer_grace: float = 10.0           # wall seconds a peer's clock may stand still holding it
    # the radio between robots (swarm.agent.radio)
    comm_range: float = math.inf       # metres within which a peer's bundle is heard (inf: all)
    message_loss: float = 0.0          # share of heard bundles lost, drawn from the seed
    fanout: int = 4                    # peers each bundle is sent to, in turn (0: all; all at
    #                                    N <= fanout + 1): what a robot hears stays flat in N
    # what it reports
    progress_period: float = 10.0      # sim seconds between progress lines
    forest_log_period: float = 1.0     # sim seconds between forest statistics logged to rerun
    pace: float = 0.0                  # sim s per wall s at most (0: as fast as it can)
    forest: dict[str, Any] = field(default_factory=dict)   # EvolutionaryForest hyperparameters

    @property
    def how(self) -> Mode:
        """What this run's mode means."""
        return MODE[self.mode]

    def forest_params(self) -> dict[str, Any]:
        """The robot's EvolutionaryForest keywords: ``ROBOT_FOREST`` overridden by ``forest``."""
        return {**ROBOT_FOREST, **self.forest}

    def check(self) -> None:
        super().check()
        if self.trust_proof < 0 or self.trust_threshold > 1:
            raise ConfigError("agent.trust_proof: must be >= 0; agent.trust_threshold: must be "
                              f"in (0, 1] (got {self.trust_proof!r}, {self.trust_threshold!r})")
        if not (self.blocked_above <= 1 and math.isfinite(self.wall_clearance)
                and self.wall_clearance >= 0):
            raise ConfigError("agent.blocked_above: must be in (0, 1]; agent.wall_clearance: "
                              ">= 0")
        if self.clock_period > self.lag_bound:
            raise ConfigError(f"agent.clock_period: must be at most agent.lag_bound "
                              f"({self.lag_bound:g}), got {self.clock_period:g}")
        if not (math.isfinite(self.pose_period) and self.pose_period >= 0):
            raise ConfigError(f"agent.pose_period: must be 0 (none) or a positive number, "
                              f"got {self.pose_period!r}")
        if not (math.isfinite(self.pace) and self.pace >= 0):
            raise ConfigError(f"agent.pace: must be 0 (unpaced) or a positive number, "
                              f"got {self.pace!r}")
        if not 0 <= self.robot < MAX_ROBOTS:
            raise ConfigError(f"agent.robot: must be 0..{MAX_ROBOTS - 1}, got {self.robot}")
        if self.seed < 0:
            raise ConfigError(f"agent.seed: must be 0 or more, got {self.seed}")
        if not self.comm_range >= 0:
            raise ConfigError(f"agent.comm_range: must be 0 or more metres (inf: unlimited), "
                              f"got {self.comm_range!r}")
        if not 0 <= self.message_loss <= 1:
            raise ConfigError(f"agent.message_loss: must be in [0, 1], got {self.message_loss!r}")
        if self.fanout < 0:
            raise ConfigError(f"agent.fanout: must be 0 (every peer) or more, got {self.fanout}")
        _check_forest(self.forest_params(), self.forest)


def _check_forest(params: dict[str, Any], table: dict[str, Any]) -> None:
    """The robot's forest keywords (``table``, the ``[forest]`` table, over ``ROBOT_FOREST``)
    against the forest's declared hyperparameters, with its own defaults where neither sets."""
    from swarm.agent.forest import EvolutionaryForest
    from swarm.agent.params import ParamError, check_params, defaults_of

    try:
        check_params(params, defaults=defaults_of(EvolutionaryForest), prefix="forest.")
    except ParamError as exc:
        note = (f" (the robot's default {exc.name}: set it in [forest] too)"
                if exc.name in ROBOT_FOREST and exc.name not in table else "")
        raise ConfigError(f"{exc}{note}") from None


@dataclass(frozen=True)
class LaunchConfig(_Section):
    """A swarm of agents started together on this machine."""

    section: ClassVar[str] = "launch"
    positive: ClassVar[tuple[str, ...]] = ("robots",)

    robots: int = 3
    swarm_id: str = "local"
    out: str = "runs/latest"
    rerun: str = ""                    # path of the .rrd recording to save ("" = none)

    def check(self) -> None:
        super().check()
        if not 1 <= self.robots <= MAX_ROBOTS:
            raise ConfigError(f"launch.robots: must be 1..{MAX_ROBOTS} (the starts a map has), "
                              f"got {self.robots}")


SECTIONS = (AgentConfig, LaunchConfig)


def load(path: str | Path | None) -> dict[str, Any]:
    """The sections of a TOML config file as checked dataclasses (defaults where absent)."""
    raw: dict[str, Any] = {}
    if path is not None:
        try:
            raw = tomllib.loads(Path(path).read_text())
        except FileNotFoundError:
            raise ConfigError(f"config file {path} does not exist") from None
        except (tomllib.TOMLDecodeError, UnicodeDecodeError) as exc:
            raise ConfigError(f"config file {path}: {exc}") from None
    names = {cls.section for cls in SECTIONS} | {"forest"}
    unknown = sorted(set(raw) - names)
    if unknown:
        raise ConfigError(f"config file {path}: unknown section [{unknown[0]}] "
                          f"(known: {', '.join(sorted(names))})")
    agent = dict(raw.get("agent", {}))
    if "forest" in raw:
        agent["forest"] = {**agent.get("forest", {}), **raw["forest"]}
    return {"agent": AgentConfig.from_dict(agent),
            "launch": LaunchConfig.from_dict(raw.get("launch", {}))}


def to_toml(sections: dict[str, Any]) -> str:
    """Print sections back as TOML that :func:`load` reads."""
    lines: list[str] = []
    for name, cfg in sections.items():
        values = cfg.to_dict()
        nested = {k: v for k, v in values.items() if isinstance(v, dict)}
        lines.append(f"[{name}]")
        lines += [f"{k} = {_toml_value(v)}" for k, v in values.items() if k not in nested]
        lines.append("")
        for key, table in nested.items():
            lines.append(f"[{key}]")
            lines += [f"{k} = {_toml_value(v)}" for k, v in table.items()]
            if key == "forest":
                lines += [f"# {k} = {_toml_value(v)}  (robot default)"
                          for k, v in ROBOT_FOREST.items() if k not in table]
            lines.append("")
    return "\n".join(lines)


def _toml_value(value: Any) -> str:
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, str):
        return '"' + value.replace("\\", "\\\\").replace('"', '\\"') + '"'
    return repr(value)
