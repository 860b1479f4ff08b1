"""swarm: simulated robots that learn terrain passability with evolutionary forests."""

__version__ = "0.1.0"
