"""Baselines as plugins: the registry, and the built-in oracle and random baselines."""
