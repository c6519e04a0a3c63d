"""Checking run-length encoded masks before pycocotools sees them.

pycocotools decodes RLE counts without bounds checks, so a hostile mask could make it write
past its buffer or score garbage. Here the compressed counts strings of many masks are parsed
in one vectorised pass (the format of pycocotools' rleFrString) and each mask is accepted only
if its runs are non-negative and add up to exactly height x width.
"""

from __future__ import annotations

from concurrent.futures import ThreadPoolExecutor

import numpy as np

# 6 x 5 bits (the last with the sign) hold any run of an image up to 2^29 pixels, and keep the
# arithmetic in int32
MAX_CHUNKS = 6
BATCH = 8192  # masks per vectorised pass: bounds the temporaries (a few MB each)


def counts_ok(strings: list[bytes], areas: list[int], threads: int = 2) -> np.ndarray:
    """For compressed counts `strings` of masks with `areas` = h * w pixels: bool [N], valid.
    Works in batches, on `threads` threads (numpy releases the GIL)."""
    batches = [(strings[i:i + BATCH], areas[i:i + BATCH]) for i in range(0, len(strings), BATCH)]
    if len(batches) <= 1 or threads <= 1:
        parts = [_counts_ok(s, a) for s, a in batches]
    else:
        with ThreadPoolExecutor(threads) as pool:
            parts = list(pool.map(lambda b: _counts_ok(*b), batches))
    return np.concatenate(parts) if parts else np.zeros(0, dtype=bool)


def _counts_ok(strings: list[bytes], areas: list[int]) -> np.ndarray:
    n = len(strings)
    lengths = np.fromiter((len(s) for s in strings), dtype=np.int64, count=n)
    ok = lengths > 0
    if not ok.any():
        return ok
    buf = np.frombuffer(b"".join(strings), dtype=np.uint8)
    # the 64-character alphabet, and a last character that ends a run (no 0x20 bit)
    outside = (buf < 48) | (buf > 48 + 63)
    if outside.any():
        ok &= np.bincount(np.repeat(np.arange(n), lengths), weights=outside, minlength=n) == 0
    last = np.cumsum(lengths)[ok] - 1
    ok[np.flatnonzero(ok)[(buf[last] - 48) & 0x20 != 0]] = False
    keep = np.flatnonzero(ok)
    if len(keep):
        ok[keep] = _runs_cover([strings[i] for i in keep], [areas[i] for i in keep])
    return ok


def _runs_cover(strings: list[bytes], areas: list[int]) -> np.ndarray:
    """Decode well-formed counts strings; True where the runs are >= 0 and sum to the area."""
    n = len(strings)
    ok = np.ones(n, dtype=bool)
    lengths = np.fromiter((len(s) for s in strings), dtype=np.int32, count=n)
    v = np.frombuffer(b"".join(strings), dtype=np.uint8) - np.uint8(48)  # 0..63
    end_idx = np.flatnonzero(v < 32).astype(np.int32)  # a run ends without the 0x20 bit
    nruns = len(end_idx)
    starts = np.empty(nruns, dtype=np.int32)
    starts[0], starts[1:] = 0, end_idx[:-1] + 1
    run_len = end_idx - starts + 1
    run_seg = np.repeat(np.arange(n, dtype=np.int32), lengths)[end_idx]  # each run's mask
    ok[run_seg[run_len > MAX_CHUNKS]] = False
    pos = np.arange(len(v), dtype=np.int32) - np.repeat(starts, run_len)
    np.minimum(pos, MAX_CHUNKS - 1, out=pos)
    chunks = (v & np.uint8(0x1F)).astype(np.int32) << (5 * pos)
    x = np.add.reduceat(chunks, starts)
    sign = (v[end_idx] & np.uint8(0x10)) != 0
    x[sign] -= (np.int64(1) << (5 * np.minimum(run_len[sign], MAX_CHUNKS))).astype(np.int32)
    # position of each run within its mask; from the 4th run on, runs are stored as deltas
    m = np.arange(nruns, dtype=np.int32) - np.searchsorted(run_seg, np.arange(n))[run_seg].astype(np.int32)
    counts = x.astype(np.int64)
    for parity in (0, 1):
        sel = np.flatnonzero((m & 1 == parity) & (m >= 1))
        if len(sel) == 0:
            continue
        # run m >= 3 adds the run two before it: cumulative sums along each mask and parity
        vals = counts[sel]
        cs = np.cumsum(vals)
        seg = run_seg[sel]
        first = np.ones(len(sel), dtype=bool)
        first[1:] = seg[1:] != seg[:-1]
        start = np.maximum.accumulate(np.where(first, np.arange(len(sel)), 0))  # of its chain
        counts[sel] = cs - (cs[start] - vals[start])
    ok[run_seg[counts < 0]] = False
    totals = np.bincount(run_seg, weights=counts, minlength=n)
    return ok & (totals == np.asarray(areas, dtype=np.float64))
