"""Worker processes that do not run the user's program again.

multiprocessing's forkserver and spawn start methods prepare each child by running the parent's
`__main__` again (as `__mp_main__`), so that functions defined there can be unpickled. Our
workers only run graspme_bench's own functions, and running the user's `__main__` again is
harmful: a plain script that calls `graspme_bench.generate_split(...)` at top level (no
`if __name__ == "__main__":`) would start a generation in every worker, and `python -` has no
file to run. While a pool of ours starts its workers, `__main__` hides what multiprocessing
reads (its `__file__` and `__spec__`), so the children import our modules only.
"""

from __future__ import annotations

import sys
from collections.abc import Iterator
from contextlib import contextmanager

_KEYS = ("__file__", "__spec__")


@contextmanager
def main_left_alone() -> Iterator[None]:
    """Within the block, processes started by multiprocessing do not re-run `__main__`."""
    main = sys.modules.get("__main__")
    saved = {k: main.__dict__[k] for k in _KEYS if main is not None and k in main.__dict__}
    try:
        if main is not None:
            main.__dict__.pop("__file__", None)
            if "__spec__" in saved:
                main.__spec__ = None
        yield
    finally:
        if main is not None:
            main.__dict__.update(saved)
