"""swarm: simulated robots that learn terrain passability with evolutionary forests and share trees."""

__version__ = "0.1.0"
