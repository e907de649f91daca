"""The SIMD-friendly log of hioc.planning.fastmath against numpy's, and the prefetch hint
(a no-op for results)."""

from __future__ import annotations

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st
from numba import njit

from hioc.planning.fastmath import neg_log, prefetch_span

_TINY = np.finfo(np.float64).tiny


@njit(error_model="numpy")
def _logs(z, out):
    for j in range(z.size):
        out[j] = neg_log(z[j])


@njit
def _prefetched_sum(x, starts):
    acc = 0.0
    for s in starts:
        prefetch_span(x, s, s + 40)
        acc += x[s]
    return acc


def _ulps(a, b):
    return np.abs(a - b) / np.spacing(np.abs(b))


@settings(max_examples=50, deadline=None)
@given(st.lists(st.floats(0.0, 1e300), min_size=1, max_size=200), st.integers(0, 2**32 - 1))
def test_neg_log_is_within_two_ulp_of_numpy(values, seed):
    """-log(z) for z >= 0, subnormals included: within 2 ulp of numpy's (1e-300 absolute near
    z = 1, where -log z ~ 0); inf at 0, -inf at inf, inf for NaN (as the solvers read it)."""
    rng = np.random.default_rng(seed)
    z = np.concatenate([values, np.exp(-rng.uniform(0, 700, 500)), rng.uniform(0.5, 2.0, 500),
                        10.0 ** rng.uniform(-323.5, 308, 500),
                        [5e-324, 1e-310, _TINY, 1.0, np.nextafter(1.0, 0), np.nextafter(1.0, 2)]])  # fmt: skip
    out = np.empty_like(z)
    _logs(z, out)
    with np.errstate(divide="ignore"):
        ref = -np.log(z)
    finite = np.isfinite(ref)
    a, b = out[finite], ref[finite]
    assert np.all((_ulps(a, b) <= 2.0) | (np.abs(a - b) <= 1e-300))
    np.testing.assert_array_equal(out[~finite], ref[~finite])
    special = np.array([0.0, np.inf, np.nan])
    _logs(special, out[:3])
    assert out[:3].tolist() == [np.inf, -np.inf, np.inf]


def test_prefetch_changes_no_result():
    x = np.arange(1000.0)
    starts = np.array([0, 990, 999, 500])  # spans that run past the end are clipped
    assert _prefetched_sum(x, starts) == x[starts].sum()
