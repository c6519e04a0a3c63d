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


def _worker_start(initializer, initargs) -> None:
    # Ctrl-C reaches the whole process group: the main process alone acts on it (it stops the
    # workers), so that a worker neither prints its own traceback nor dies half-way on its own.
    import signal

    signal.signal(signal.SIGINT, signal.SIG_IGN)
    if initializer is not None:
        initializer(*initargs)


@contextmanager
def worker_pool(workers: int, initializer=None, initargs: tuple = ()) -> Iterator:
    """A ProcessPoolExecutor of forkserver workers that do not re-run `__main__`. Interrupted
    (Ctrl-C to the group or to the main process alone, SIGTERM), it stops its workers at once
    rather than wait for their tasks; the interruption goes on up, so the command ends in the
    CLI's one line."""
    from concurrent.futures import ProcessPoolExecutor
    from multiprocessing import get_context

    with main_left_alone(), ProcessPoolExecutor(workers, mp_context=get_context("forkserver"),
                                                initializer=_worker_start,
                                                initargs=(initializer, initargs)) as pool:
        try:
            yield pool
        except BaseException:
            # terminate, not cancel: cancelling first trips CPython 3.11's executor thread; the
            # pool then fails its futures itself and the `with` ends at once
            for proc in list((getattr(pool, "_processes", None) or {}).values()):
                proc.terminate()
            # a task bigger than the pipe's buffer leaves the queue's feeder thread blocked
            # mid-write with no reader left; the pool's clean-up would wait for it forever
            queue = getattr(pool, "_call_queue", None)
            if queue is not None:
                queue.cancel_join_thread()
            raise


def results_in_order(pool, fn, items) -> Iterator:
    """fn(item) for each item on the pool's workers, yielded in the items' order. Unlike
    Executor.map, stopping early cancels nothing: on CPython 3.11 a cancelled future makes the
    pool's own thread fail with a traceback when the workers are then stopped."""
    futures = [pool.submit(fn, x) for x in items]
    for f in futures:
        yield f.result()
