"""Counter-based normal draws (core/normals.py): the distribution, and no stream."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy import stats

from swarmftc.core.normals import normals


@pytest.fixture(scope="module")
def draws():
    return normals(seed=11, first=0, count=400_000, size=10)  # 4e6 draws


def test_draws_are_standard_normal(draws):
    x = draws.ravel()
    se = 1 / np.sqrt(x.size)
    assert abs(x.mean()) < 5 * se
    assert abs(x.var() - 1) < 5 * np.sqrt(2) * se
    assert abs(stats.skew(x)) < 5 * np.sqrt(6) * se
    assert abs(stats.kurtosis(x)) < 5 * np.sqrt(24) * se
    assert stats.kstest(x, "norm").pvalue > 1e-4


@pytest.mark.parametrize("c", [1.0, 2.0, 3.0, 3.6541528853610088, 4.0, 4.5])
def test_tail_mass_matches_the_normal(draws, c):
    """Both slow paths: the wedges (|x| < 3.65) and the tail beyond the base strip."""
    x = draws.ravel()
    p = 2 * stats.norm.sf(c)
    hits = int(np.sum(np.abs(x) > c))
    lo, hi = stats.binom.interval(1 - 1e-6, x.size, p)
    assert lo <= hits <= hi, (c, hits, p * x.size)


def test_draws_are_uncorrelated_across_steps_indices_and_seeds(draws):
    other = normals(seed=12, first=0, count=400_000, size=10)
    bound = 5 / np.sqrt(len(draws))
    for a, b in [(draws[:-1, 0], draws[1:, 0]), (draws[:, 0], draws[:, 1]),
                 (draws[:, 3], other[:, 3])]:
        assert abs(np.corrcoef(a, b)[0, 1]) < bound


@settings(max_examples=30, deadline=None)
@given(seed=st.integers(0, 2**62), first=st.integers(0, 10**6),
       cut=st.integers(0, 50), size=st.integers(1, 12))
def test_any_chunking_reads_the_same_numbers(seed, first, cut, size):
    whole = normals(seed, first, 50, size)
    parts = np.concatenate([normals(seed, first, cut, size),
                            normals(seed, first + cut, 50 - cut, size)])
    np.testing.assert_array_equal(whole, parts)
    np.testing.assert_array_equal(normals(seed, first, 50, size + 3)[:, :size], whole)


def test_lane_draws_equal_the_scalar_draws():
    """fill_lane_normals (the fast path vectorised over trials, the slow one after) reads
    the very numbers of normals() for each trial's seed, slow-path draws included."""
    from swarmftc.core.normals import fill_lane_normals, step_key

    seeds = np.arange(40, 104, dtype=np.int64)  # 64 lanes
    steps, size = 300, 10
    per_seed = np.stack([normals(int(s), 0, steps, size, scale=0.03) for s in seeds])
    out = np.empty((size, len(seeds)))
    words, outside = np.empty(len(seeds), np.uint64), np.empty(len(seeds), np.bool_)
    slow = 0
    for step in range(steps):
        keys = np.array([step_key(int(s), step) for s in seeds], dtype=np.uint64)
        fill_lane_normals(keys, 0.03, out, words, outside)
        np.testing.assert_array_equal(out.T, per_seed[:, step])
        slow += int(outside.sum())
    assert slow > 100  # of the last index's 19,200 draws, about 1.5 % took the slow path
