"""Checking run-length encoded masks before pycocotools sees them.

pycocotools decodes RLE counts without bounds checks, so a hostile mask could make it write
past its buffer or score garbage. Here the compressed counts strings of many masks are parsed
in one vectorised pass (the format of pycocotools' rleFrString) and each mask is accepted only
if its runs are non-negative and add up to exactly height x width.
"""

from __future__ import annotations

import numpy as np

# 6 x 5 bits (the last with the sign) hold any run of an image up to 2^29 pixels, and keep the
# arithmetic in int32
MAX_CHUNKS = 6
# masks per vectorised pass: its temporaries (a few hundred kB) stay in the CPU's cache; at
# 8192 they did not, and the same work took 3 to 10 times as long (docs/BENCHMARKS.md)
BATCH = 256


def counts_ok(strings: list[bytes], areas: list[int]) -> np.ndarray:
    """For compressed counts `strings` of masks with `areas` = h * w pixels: bool [N], valid.
    Works in batches of BATCH masks (one thread: two were slower on two cores)."""
    parts = [_counts_ok(strings[i:i + BATCH], areas[i:i + BATCH]) for i in range(0, len(strings), BATCH)]
    return np.concatenate(parts) if parts else np.zeros(0, dtype=bool)


def _counts_ok(strings: list[bytes], areas: list[int]) -> np.ndarray:
    n = len(strings)
    lengths = np.fromiter((len(s) for s in strings), dtype=np.int64, count=n)
    ok = lengths > 0
    if not ok.any():
        return ok
    v = np.frombuffer(b"".join(strings), dtype=np.uint8) - np.uint8(48)  # 0..63; else wrapped past
    ends = np.cumsum(lengths)
    # the 64-character alphabet, and a last character that ends a run (no 0x20 bit)
    outside = v > 63
    if outside.any():
        ok &= np.bincount(np.repeat(np.arange(n), lengths), weights=outside, minlength=n) == 0
    ok[ok] &= v[ends[ok] - 1] < 32
    if ok.all():  # the common case: decode the characters as they are
        return _runs_cover(v, lengths, areas)
    keep = np.flatnonzero(ok)
    if len(keep):
        kept = [strings[i] for i in keep]
        ok[keep] = _runs_cover(np.frombuffer(b"".join(kept), dtype=np.uint8) - np.uint8(48),
                               lengths[keep], [areas[i] for i in keep])
    return ok


def _runs_cover(v: np.ndarray, lengths: np.ndarray, areas: list[int]) -> np.ndarray:
    """Decode well-formed counts strings (their characters - 48 one after the other, `v`, and
    their `lengths`); True where the runs are >= 0 and sum to the area."""
    n = len(lengths)
    ok = np.ones(n, dtype=bool)
    end_idx = np.flatnonzero(v < 32)  # a run ends without the 0x20 bit
    nruns = len(end_idx)
    starts = np.empty(nruns, dtype=np.int64)
    starts[0], starts[1:] = 0, end_idx[:-1] + 1
    run_len = end_idx - starts + 1
    # each mask's first run, and each run's mask and position in it
    char_start = np.zeros(n, dtype=np.int64)
    np.cumsum(lengths[:-1], out=char_start[1:])
    first_run = np.searchsorted(end_idx, char_start)
    runs_of = np.diff(first_run, append=nruns)
    run_seg = np.repeat(np.arange(n), runs_of)
    m = np.arange(nruns) - np.repeat(first_run, runs_of)
    low = (v & np.uint8(0x1F)).astype(np.int64)
    x = low[starts]  # most runs are one character: the others get theirs added one by one
    longer = np.flatnonzero(run_len > 1)
    for p in range(1, MAX_CHUNKS):
        if len(longer) == 0:
            break
        x[longer] += low[starts[longer] + p] << (5 * p)
        longer = longer[run_len[longer] > p + 1]
    ok[run_seg[run_len > MAX_CHUNKS]] = False
    sign = (v[end_idx] & np.uint8(0x10)) != 0
    x[sign] -= np.int64(1) << (5 * np.minimum(run_len[sign], MAX_CHUNKS))
    # from the 4th run of a mask on, a run is stored as its difference to the run two before:
    # cumulative sums along every other run, restarted at each mask's first three
    counts = np.empty_like(x)
    idx = np.arange((nruns + 1) // 2)
    for par in (0, 1):
        sub = x[par::2]
        cs = np.cumsum(sub)
        k = len(sub)
        start = np.maximum.accumulate(np.where(m[par::2] <= 2, idx[:k], 0))
        counts[par::2] = cs - cs[start] + sub[start]
    ok[run_seg[counts < 0]] = False
    totals = np.add.reduceat(counts, first_run)
    return ok & (totals == np.asarray(areas, dtype=np.int64))
