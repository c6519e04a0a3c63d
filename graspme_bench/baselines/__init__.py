"""Baselines as plugins: the registry, the options plugins declare, and the built-in oracle,
random and maskrcnn baselines.

`graspme_bench.baselines.run(name, subset_dir, options)` runs one (its options checked and
completed), `.train(...)` trains one that offers it, `.get(name)` and `.known()` are the
registry's (baselines/registry.py), `Option` declares a plugin's option (baselines/options.py)."""

from graspme_bench.baselines.options import Option
from graspme_bench.baselines.registry import get, known, run, train

__all__ = ["Option", "get", "known", "run", "train"]
