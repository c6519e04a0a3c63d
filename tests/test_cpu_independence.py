"""The official bytes do not depend on the CPU (docs/FORMAT.md, "Floats").

Each setting below makes a fresh interpreter compute as another machine would: OpenBLAS's most
generic kernel (Prescott: no FMA, SSE3) or the AVX2 one (Haswell) instead of this machine's;
numpy with its AVX2 and AVX-512 loops switched off (only its X86_V2 baseline: no SVML); the C
library's maths without its FMA and AVX2 variants. Every locked scene of Simple, and a sample of
the other splits, is regenerated under each and compared with the committed lock, field by
field. Before benchmark 1.3 (products through BLAS, floats at full precision) Prescott changed
the annotations of every locked scene.

The stored precision (1e-9) would hide a last-bit difference, so the BLAS and numpy settings are
also compared with this machine's defaults at full precision (nothing rounded): the arithmetic
itself must be bit-identical. The C library's FMA variants are not held to that: pybullet's own
arithmetic calls them, and a last-bit difference in a settled pose is what the rounding absorbs.
"""

import json
import os
import platform
import subprocess
import sys
from pathlib import Path

import pytest

from graspme_bench.specs.registry import SPLITS, read_lock

ROOT = Path(__file__).resolve().parent.parent
SETTINGS = {
    "openblas-prescott": {"OPENBLAS_CORETYPE": "Prescott"},
    "openblas-haswell": {"OPENBLAS_CORETYPE": "Haswell"},
    "numpy-x86-v2": {"NPY_DISABLE_CPU_FEATURES": "X86_V3 X86_V4"},
    "libc-no-fma": {"GLIBC_TUNABLES": "glibc.cpu.hwcaps=-AVX2,-FMA,-AVX512F"},
}
BIT_EXACT = ("openblas-prescott", "openblas-haswell", "numpy-x86-v2")


def _child(env: dict, *args: str):
    r = subprocess.run([sys.executable, "-m", "tests.lock_regen", *args], cwd=ROOT, env=env,
                       capture_output=True, text=True, timeout=900)
    assert r.returncode == 0, r.stderr[-2000:]
    return json.loads(r.stdout.strip().splitlines()[-1])


@pytest.fixture(scope="module")
def raw_here() -> dict:
    """Full-precision annotation digests of the sampled scenes, with this machine's defaults."""
    return {split: _child(dict(os.environ), "--raw", split, *_picks(split, False)) for split in SPLITS}


def _picks(split: str, every: bool) -> list[str]:
    lock = read_lock(split)
    out = []
    for n, (subset, entries) in enumerate(lock["subsets"].items()):
        idx = [e["index"] for e in entries]
        if not every:  # two of its first scenes and its last locked one, a different pair a subset
            idx = [idx[(5 * n + 2) % 20], idx[(5 * n + 11) % 20], idx[-1]]
        out.append(f"{subset}:{','.join(map(str, idx))}")
    return out


@pytest.mark.slow
@pytest.mark.skipif(platform.machine() not in ("x86_64", "AMD64"), reason="x86-64 CPU kernels")
@pytest.mark.parametrize("setting", sorted(SETTINGS))
def test_locked_scenes_are_the_same_bytes_under_other_cpu_kernels(setting, raw_here):
    env = {**os.environ, **SETTINGS[setting]}
    bad = []
    for split in SPLITS:
        bad += _child(env, split, *_picks(split, split == "simple"))
        if setting in BIT_EXACT:
            raw = _child(env, "--raw", split, *_picks(split, False))
            bad += [f"{split}/{k}: unrounded annotations differ from this machine's defaults"
                    for k in raw if raw[k] != raw_here[split][k]]
    assert not bad, f"{setting}:\n" + "\n".join(bad)
