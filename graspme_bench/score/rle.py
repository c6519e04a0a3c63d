"""Checking run-length encoded masks before pycocotools sees them.

pycocotools decodes RLE counts without bounds checks, so a hostile mask could make it write
past its buffer or score garbage. Here the compressed counts strings of many masks are parsed
in one vectorised pass (the format of pycocotools' rleFrString) and each mask is accepted only
if its runs are non-negative and add up to exactly height x width.
"""

from __future__ import annotations

import numpy as np

MAX_CHUNKS = 7  # 7 x 5 bits hold any run of a mask up to 2^34 pixels


def counts_ok(strings: list[bytes], areas: list[int]) -> np.ndarray:
    """For compressed counts `strings` of masks with `areas` = h * w pixels: bool [N], valid."""
    n = len(strings)
    ok = np.zeros(n, dtype=bool)
    # first the cheap checks: the 64-character alphabet, and a last character that ends a run
    for i, s in enumerate(strings):
        ok[i] = len(s) > 0 and min(s) >= 48 and max(s) <= 48 + 63 and not (s[-1] - 48) & 0x20
    keep = np.flatnonzero(ok)
    if len(keep):
        ok[keep] = _runs_cover([strings[i] for i in keep], [areas[i] for i in keep])
    return ok


def _runs_cover(strings: list[bytes], areas: list[int]) -> np.ndarray:
    """Decode well-formed counts strings; True where the runs are >= 0 and sum to the area."""
    n = len(strings)
    ok = np.ones(n, dtype=bool)
    lengths = np.fromiter((len(s) for s in strings), dtype=np.int64, count=n)
    v = np.frombuffer(b"".join(strings), dtype=np.uint8).astype(np.int64) - 48
    seg = np.repeat(np.arange(n), lengths)
    ends = (v & 0x20) == 0  # a run ends at a character without the continuation bit
    run_id = np.concatenate([[0], np.cumsum(ends)[:-1]])
    run_start = np.flatnonzero(np.concatenate([[True], ends[:-1]]))
    pos = np.arange(len(v)) - run_start[run_id]
    ok[np.unique(seg[pos >= MAX_CHUNKS])] = False
    pos = np.minimum(pos, MAX_CHUNKS - 1)
    nruns = int(ends.sum())
    x = np.zeros(nruns, dtype=np.int64)
    np.add.at(x, run_id, (v & 0x1F) << (5 * pos))
    end_idx = np.flatnonzero(ends)
    sign = (v[end_idx] & 0x10) != 0
    x[sign] -= np.int64(1) << (5 * (pos[end_idx][sign] + 1))
    run_seg = seg[end_idx]
    # position of each run within its mask; from the 4th run on, runs are stored as deltas
    first_run = np.searchsorted(run_seg, np.arange(n))
    m = np.arange(nruns) - first_run[run_seg]
    counts = x.copy()
    for parity in (0, 1):
        sel = np.flatnonzero((m % 2 == parity) & (m >= 1))
        if len(sel) == 0:
            continue
        # run m >= 3 adds the run two before it: cumulative sums along each mask and parity
        vals = x[sel]
        cs = np.cumsum(vals)
        grp = run_seg[sel]
        start = np.searchsorted(grp, grp)
        counts[sel] = cs - (cs[start] - vals[start])
    ok[np.unique(run_seg[counts < 0])] = False
    totals = np.zeros(n, dtype=np.int64)
    np.add.at(totals, run_seg, counts)
    return ok & (totals == np.asarray(areas, dtype=np.int64))
