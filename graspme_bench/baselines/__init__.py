"""Baselines as plugins: the registry, and the built-in oracle and random baselines.

`graspme_bench.baselines.get(name)` and `.known()` are the registry's (baselines/registry.py)."""

from graspme_bench.baselines.registry import get, known

__all__ = ["get", "known"]
