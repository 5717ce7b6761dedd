"""The report's statistics against known values and brute force."""

from __future__ import annotations

import itertools
import math

import numpy as np
import pytest

from causalplan.report.stats import (
    betainc,
    mean_ci,
    paired_bootstrap_ci,
    t_cdf,
    t_ppf,
    wilcoxon_signed_rank,
)


@pytest.mark.parametrize(("df", "expected"), [(1, 12.7062), (2, 4.3027), (9, 2.2622), (30, 2.0423), (1e6, 1.9600)])
def test_t_quantiles(df: float, expected: float) -> None:
    assert t_ppf(0.975, df) == pytest.approx(expected, abs=1e-4)
    assert t_cdf(t_ppf(0.9, df), df) == pytest.approx(0.9, abs=1e-9)


def test_betainc_symmetry() -> None:
    for a, b, x in [(0.5, 0.5, 0.3), (2.0, 5.0, 0.2), (10.0, 0.5, 0.9)]:
        assert betainc(a, b, x) == pytest.approx(1 - betainc(b, a, 1 - x), abs=1e-12)


def test_mean_ci() -> None:
    ci = mean_ci([1.0, 2.0, 3.0, 4.0])
    assert ci.mean == 2.5
    assert ci.half_width == pytest.approx(3.1824 * math.sqrt(5 / 3) / 2, abs=1e-3)
    assert math.isnan(mean_ci([5.0]).low) and mean_ci([5.0]).mean == 5.0
    assert mean_ci([5.0]).missing == "n too small"
    same = mean_ci([7.0, 7.0, 7.0])  # no spread: no interval (it was the zero-width [7.0, 7.0])
    assert math.isnan(same.low) and math.isnan(same.high) and same.missing == "no spread" and same.mean == 7.0


def _brute_force_p(diffs: list[float]) -> float:
    """Two-sided p by enumerating every sign pattern of the ranked |differences|."""
    d = np.array([x for x in diffs if x != 0])
    absd = np.abs(d)
    ranks = np.array([np.mean(np.where(np.sort(absd) == v)[0] + 1) for v in absd])
    w = ranks[d > 0].sum()
    mean = ranks.sum() / 2
    patterns = itertools.product([0, 1], repeat=len(d))
    hits = sum(1 for signs in patterns if abs((ranks * np.array(signs)).sum() - mean) >= abs(w - mean) - 1e-9)
    return hits / 2 ** len(d)


@pytest.mark.parametrize(
    "diffs",
    [[1, 2, 3, 4, 5], [1, -2, 3, 4, 5, 6, 7, 8, 9, 10], [5, 5, -5, 10, 10, 0, -2, 3, 3, 3, 8], [-1, -1, -1, 2]],
)
def test_wilcoxon_exact_matches_enumeration(diffs: list[float]) -> None:
    res = wilcoxon_signed_rank(diffs)
    assert res.method == "exact"
    assert res.p_value == pytest.approx(_brute_force_p(diffs), abs=1e-12)


def test_wilcoxon_known_values_and_normal_branch() -> None:
    assert wilcoxon_signed_rank([1, 2, 3, 4, 5]).p_value == pytest.approx(0.0625)
    assert wilcoxon_signed_rank([0, 0]).p_value == 1.0
    rng = np.random.default_rng(0)
    d = rng.normal(0.0, 1.0, 60)
    exact = wilcoxon_signed_rank(d).p_value
    normal = wilcoxon_signed_rank(np.concatenate([d, [0.0001]])).p_value  # 61 values: normal approximation
    assert wilcoxon_signed_rank(np.concatenate([d, [0.0001]])).method == "normal"
    assert normal == pytest.approx(exact, abs=0.03)


def test_bootstrap_is_seeded_and_covers_the_mean() -> None:
    d = [1.0, 2.0, 3.0, 4.0, 10.0]
    assert paired_bootstrap_ci(d, seed=1) == paired_bootstrap_ci(d, seed=1)
    low, high = paired_bootstrap_ci(d)
    assert low < np.mean(d) < high
    assert all(math.isnan(x) for x in paired_bootstrap_ci([1.0]))


def test_the_bootstrap_draws_in_chunks_what_it_drew_at_once(monkeypatch: pytest.MonkeyPatch) -> None:
    """Resamples drawn a few rows at a time (bounded memory: 10,000 resamples of a million pairs at once are 75 GiB)
    are the draws of all at once: the interval is the same, to the bit."""
    from causalplan.report import stats

    d = np.random.default_rng(3).normal(2.0, 5.0, size=257)
    rng = np.random.default_rng(0)
    means = d[rng.integers(0, d.size, size=(10_000, d.size))].mean(axis=1)
    alpha = (1.0 - 0.95) / 2.0
    at_once = (float(np.quantile(means, alpha)), float(np.quantile(means, 1.0 - alpha)))
    assert paired_bootstrap_ci(d) == at_once  # 257 × 10,000 < BOOTSTRAP_CHUNK: one chunk
    monkeypatch.setattr(stats, "BOOTSTRAP_CHUNK", 257 * 3 + 5)  # 3 resamples a chunk, the last chunk of 1
    assert paired_bootstrap_ci(d) == at_once


def test_many_differences_of_few_values_are_resampled_by_value(monkeypatch: pytest.MonkeyPatch) -> None:
    """40,000 differences of 5 values: resampled as how often each value comes (multinomial), the interval is the one
    of resampling the differences — both within Monte-Carlo error (the 2.5 % quantile of 10,000 resamples has a
    standard error of ~0.03 standard errors of the mean) of the normal interval mean ± 1.96 · s/√n, and of each other."""
    from causalplan.report import stats

    d = np.random.default_rng(7).choice([-50.0, -12.5, 0.0, 12.5, 50.0], p=[0.2, 0.2, 0.2, 0.15, 0.25], size=40_000)
    se = float(d.std(ddof=1)) / math.sqrt(d.size)
    normal = (float(d.mean()) - 1.959964 * se, float(d.mean()) + 1.959964 * se)
    by_value = paired_bootstrap_ci(d)
    monkeypatch.setattr(stats, "BY_VALUE_FROM", 10**9)  # every difference resampled
    by_difference = paired_bootstrap_ci(d)
    for low, high in (by_value, by_difference):
        assert abs(low - normal[0]) < 0.12 * se and abs(high - normal[1]) < 0.12 * se
    assert by_value != by_difference  # two ways of drawing
    assert abs(by_value[0] - by_difference[0]) < 0.15 * se and abs(by_value[1] - by_difference[1]) < 0.15 * se
