"""The search's own Mersenne Twister gives exactly the numbers of numba's ``np.random.randint`` for the same
seed (so the faster search plays what it played with numba's generator), and its reciprocal screening tables."""

from __future__ import annotations

import numpy as np
import pytest
from numba import njit

from causalplan.planners.pomcp import _kernel


@njit
def numba_draws(seed: int, ns: np.ndarray) -> np.ndarray:
    np.random.seed(seed)
    out = np.empty(len(ns), dtype=np.int64)
    for j in range(len(ns)):
        out[j] = np.random.randint(0, ns[j])
    return out


@njit
def own_draws(seed: int, ns: np.ndarray) -> np.ndarray:
    state = np.empty(2 * _kernel.MT_N, dtype=np.int64)
    rix = _kernel.mt_seed(state, seed)
    out = np.empty(len(ns), dtype=np.int64)
    for j in range(len(ns)):
        out[j], rix = _kernel.mt_randint(state, rix, ns[j])
    return out


@pytest.mark.parametrize("seed", [0, 1, 5489, 123456789, 2**32 - 1])
def test_own_generator_draws_numbas_numbers(seed):
    rng = np.random.default_rng(seed % 1000)
    ns = rng.integers(1, 20_000, size=4000)  # several twists (a twist every 624 words)
    ns[::7] = 1  # no word drawn
    ns[::11] = 2
    ns[::13] = 2**31 + 1  # about half the words rejected
    ns[::17] = 2**32
    ns[::19] = 78
    assert np.array_equal(own_draws(seed, ns), numba_draws(seed, ns))


def test_reciprocal_tables():
    table = _kernel.reciprocals(5)
    assert table.shape == (6, 2)
    assert table[4, 0] == 0.25 and table[4, 1] == 0.5
    assert table[3, 0] == 1.0 / 3 and table[3, 1] == 1.0 / np.sqrt(3)


def test_warm_kernels_fills_an_empty_numba_cache_once(tmp_path):
    """In a fresh interpreter with an empty cache folder: cold, then warm after warm_kernels(), and a second call
    finds it warm (the local executor calls it before starting worker processes)."""
    import os
    import subprocess
    import sys

    child = (
        "from causalplan.planners.pomcp import kernels_cached, warm_kernels; before = kernels_cached(); warm_kernels();"
        "print(before, kernels_cached())"
    )
    env = dict(os.environ, NUMBA_CACHE_DIR=str(tmp_path))
    out = subprocess.run([sys.executable, "-c", child], env=env, capture_output=True, text=True, timeout=600)
    assert out.returncode == 0, out.stderr[-2000:]
    assert out.stdout.split() == ["False", "True"]
    assert len(list(tmp_path.rglob("*.nbi"))) >= 3
    again = subprocess.run([sys.executable, "-c", child], env=env, capture_output=True, text=True, timeout=600)
    assert again.stdout.split() == ["True", "True"], again.stderr[-2000:]
