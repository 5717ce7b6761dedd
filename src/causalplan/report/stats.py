"""Small statistics for the report, in numpy only (no scipy).

- :func:`mean_ci` — mean with the Student-t 95 % interval, m ± t(0.975, n−1) · s/√n; none (NaN
  bounds) from fewer than two values or from values that do not vary (:attr:`MeanCI.missing` says
  which); :func:`clip_ci` cuts it to the values' possible range (the report marks a cut interval).
  :class:`Moments` gives the same interval from values read one at a time (count, sums, least and greatest).
- :func:`mean_of_means_ci` — the mean of K means with the same kind of interval: the t interval of
  their sum of squared standard errors with Welch–Satterthwaite degrees of freedom (for K = 1 it *is*
  the one mean's interval: one definition of a cell's interval wherever the cell is shown).
- :func:`wilson_ci` — Wilson score 95 % interval of a proportion (failure-class rates).
- :func:`paired_bootstrap_ci` — percentile bootstrap interval of a mean paired difference (of many differences
  with few distinct values, resampled as how often each value comes).
- :func:`wilcoxon_signed_rank` — two-sided Wilcoxon signed-rank test of paired differences
  (zeros dropped, average ranks for ties). Exact (conditional on the ranks, so valid with
  ties) for up to :data:`EXACT_MAX_N` non-zero differences, else the normal approximation
  with tie and continuity corrections.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, replace

import numpy as np

EXACT_MAX_N = 60


def _betacf(a: float, b: float, x: float) -> float:
    """Continued fraction of the incomplete beta function (modified Lentz)."""
    tiny = 1e-300
    qab, qap, qam = a + b, a + 1.0, a - 1.0
    c, d = 1.0, 1.0 - qab * x / qap
    d = 1.0 / (d if abs(d) > tiny else tiny)
    h = d
    for m in range(1, 300):
        m2 = 2 * m
        aa = m * (b - m) * x / ((qam + m2) * (a + m2))
        d = 1.0 + aa * d
        d = 1.0 / (d if abs(d) > tiny else tiny)
        c = 1.0 + aa / c
        c = c if abs(c) > tiny else tiny
        h *= d * c
        aa = -(a + m) * (qab + m) * x / ((a + m2) * (qap + m2))
        d = 1.0 + aa * d
        d = 1.0 / (d if abs(d) > tiny else tiny)
        c = 1.0 + aa / c
        c = c if abs(c) > tiny else tiny
        delta = d * c
        h *= delta
        if abs(delta - 1.0) < 1e-14:
            break
    return h


def betainc(a: float, b: float, x: float) -> float:
    """Regularized incomplete beta function I_x(a, b)."""
    if x <= 0.0:
        return 0.0
    if x >= 1.0:
        return 1.0
    ln = math.lgamma(a + b) - math.lgamma(a) - math.lgamma(b) + a * math.log(x) + b * math.log1p(-x)
    front = math.exp(ln)
    if x < (a + 1.0) / (a + b + 2.0):
        return front * _betacf(a, b, x) / a
    return 1.0 - front * _betacf(b, a, 1.0 - x) / b


def t_cdf(t: float, df: float) -> float:
    """P(T ≤ t) for Student's t with ``df`` degrees of freedom."""
    tail = 0.5 * betainc(df / 2.0, 0.5, df / (df + t * t))
    return 1.0 - tail if t >= 0 else tail


def t_ppf(q: float, df: float) -> float:
    """The q-quantile of Student's t (bisection on :func:`t_cdf`)."""
    if not 0.0 < q < 1.0:
        raise ValueError("q must be in (0, 1)")
    if q < 0.5:
        return -t_ppf(1.0 - q, df)
    lo, hi = 0.0, 1.0
    while t_cdf(hi, df) < q:
        hi *= 2.0
    for _ in range(200):
        mid = 0.5 * (lo + hi)
        if t_cdf(mid, df) < q:
            lo = mid
        else:
            hi = mid
        if hi - lo < 1e-12:
            break
    return 0.5 * (lo + hi)


#: Why a mean has no interval (:attr:`MeanCI.missing`): one value, or values that do not vary.
TOO_FEW, NO_SPREAD = "n too small", "no spread"


@dataclass(frozen=True)
class MeanCI:
    n: int
    mean: float
    low: float
    high: float
    se: float
    missing: str = ""  # why there is no interval: TOO_FEW, NO_SPREAD ("" when there is one)

    @property
    def half_width(self) -> float:
        return (self.high - self.low) / 2.0


def mean_ci(values: Sequence[float], level: float = 0.95) -> MeanCI:
    """Mean and the t interval m ± t(0.5 + level/2, n − 1) · s/√n. No interval (NaN bounds, ``missing``
    saying why) from fewer than two values, nor from values that do not vary: a zero-width interval
    from a sample ([65.0, 65.0]) claims a certainty the sample cannot give."""
    x = np.asarray(values, dtype=float)
    n = int(x.size)
    if n == 0:
        return t_interval(0, math.nan, math.nan, level)
    return t_interval(n, float(x.mean()), float(x.std(ddof=1)) if n > 1 else math.nan, level)


def t_interval(n: int, m: float, sd: float, level: float = 0.95, spread: bool = True) -> MeanCI:
    """The t interval of a mean ``m`` of ``n`` values with standard deviation ``sd`` (:func:`mean_ci`'s, for values
    read one at a time: :class:`Moments`). ``spread`` False: the values are all equal (no interval)."""
    if n == 0:
        return MeanCI(0, math.nan, math.nan, math.nan, math.nan, TOO_FEW)
    if n < 2:
        return MeanCI(n, m, math.nan, math.nan, math.nan, TOO_FEW)
    se = sd / math.sqrt(n)
    if not spread or se <= 1e-12 * max(1.0, abs(m)):
        return MeanCI(n, m, math.nan, math.nan, 0.0, NO_SPREAD)
    half = t_ppf(0.5 + level / 2.0, n - 1) * se
    return MeanCI(n, m, m - half, m + half, se)


class Moments:
    """Values seen one at a time, kept as their count, sum and sum of squares (about the first value, so that
    values far from 0 lose no digits), least and greatest: their mean and its t interval (:meth:`ci`, the
    interval of :func:`mean_ci`) without keeping them. The report reads a store of a million episodes so."""

    __slots__ = ("high", "low", "n", "shift", "squares", "total")

    def __init__(self) -> None:
        self.n = 0
        self.shift = self.total = self.squares = 0.0
        self.low, self.high = math.inf, -math.inf

    def add(self, x: float) -> None:
        if not self.n:
            self.shift = x
        self.n += 1
        d = x - self.shift
        self.total += d
        self.squares += d * d
        if x < self.low:
            self.low = x
        if x > self.high:
            self.high = x

    @property
    def mean(self) -> float:
        return self.shift + self.total / self.n if self.n else math.nan

    def ci(self, level: float = 0.95) -> MeanCI:
        if self.n < 2:
            return t_interval(self.n, self.mean, math.nan, level)
        var = max(self.squares - self.total * self.total / self.n, 0.0) / (self.n - 1)
        return t_interval(self.n, self.mean, math.sqrt(var), level, spread=self.high > self.low)


def mean_of_means_ci(cis: Sequence[MeanCI], level: float = 0.95) -> MeanCI:
    """The mean M = Σ m_k / K of K means and its t interval M ± t(0.5 + level/2, ν) · SE with
    SE = √(Σ se_k²) / K and ν = (Σ se_k²)² / Σ (se_k⁴ / (n_k − 1)) (Welch–Satterthwaite): the interval
    of the average over *these* K groups from the spread inside each (the groups are fixed, as the
    objects of a benchmark are; the spread between them is not in it). For K = 1 it is
    :func:`mean_ci`'s interval. None when a group has too few values, or none of them varies.
    ``n`` is the total number of values."""
    k = len(cis)
    total = sum(c.n for c in cis)
    if k == 0:
        return MeanCI(0, math.nan, math.nan, math.nan, math.nan, TOO_FEW)
    m = float(np.mean([c.mean for c in cis]))
    if any(c.n < 2 for c in cis):
        return MeanCI(total, m, math.nan, math.nan, math.nan, TOO_FEW)
    var = [c.se * c.se for c in cis]
    if sum(var) <= 0:
        return MeanCI(total, m, math.nan, math.nan, 0.0, NO_SPREAD)
    df = sum(var) ** 2 / sum(v * v / (c.n - 1) for v, c in zip(var, cis, strict=True))
    se = math.sqrt(sum(var)) / k
    half = t_ppf(0.5 + level / 2.0, df) * se
    return MeanCI(total, m, m - half, m + half, se)


def clip_ci(ci: MeanCI, low: float, high: float) -> tuple[MeanCI, str]:
    """The interval cut to the possible range [low, high] of the values, and which bounds were cut
    (``""``, ``"low"``, ``"high"`` or ``"low+high"``): a t interval of few values can run far outside
    it (two episodes at -100 % and 100 % give ±1270.6)."""
    if math.isnan(ci.low) or math.isnan(ci.high):
        return ci, ""
    return replace(ci, low=max(ci.low, low), high=min(ci.high, high)), clipped_bounds(ci.low < low, ci.high > high)


def clipped_bounds(low: bool, high: bool) -> str:
    """``low``, ``high``, ``low+high`` or ``""``: which bounds of an interval were cut to the possible range."""
    return "+".join(name for name, cut in (("low", low), ("high", high)) if cut)


def wilson_ci(successes: int, n: int, level: float = 0.95) -> tuple[float, float]:
    """Wilson score interval of a proportion successes / n (NaN bounds for n = 0).

    (p̂ + z²/2n ± z·√(p̂(1 − p̂)/n + z²/4n²)) / (1 + z²/n), z the normal (0.5 + level/2)-quantile.
    """
    if n <= 0:
        return (math.nan, math.nan)
    z = _normal_ppf(0.5 + level / 2.0)
    p = successes / n
    denom = 1.0 + z * z / n
    centre = (p + z * z / (2 * n)) / denom
    half = z * math.sqrt(p * (1.0 - p) / n + z * z / (4.0 * n * n)) / denom
    return (max(0.0, centre - half), min(1.0, centre + half))


def _normal_ppf(q: float) -> float:
    """The standard normal q-quantile (bisection on erf; 1.959964 for q = 0.975)."""
    lo, hi = -10.0, 10.0
    for _ in range(100):
        mid = 0.5 * (lo + hi)
        if 0.5 * math.erfc(-mid / math.sqrt(2.0)) < q:
            lo = mid
        else:
            hi = mid
    return 0.5 * (lo + hi)


#: The fewest pairs a paired comparison gives an interval and a test for without a warning: with n
#: non-zero differences the exact two-sided signed-rank p is at least 2 / 2ⁿ, so below 6 pairs (5:
#: 0.0625) it cannot reach 0.05; and a percentile bootstrap of fewer pairs covers far less than 95 %.
MIN_PAIRS = 6


#: Resampled values drawn at a time by :func:`paired_bootstrap_ci` (32 MiB of indices): all 10,000 resamples of a
#: million pairs at once would need 75 GiB.
BOOTSTRAP_CHUNK = 1 << 22


#: From this many differences on, :func:`paired_bootstrap_ci` draws, when the differences take few distinct values
#: (at most one in :data:`BY_VALUE_SHARE`), how many times each value is resampled instead of which differences are.
BY_VALUE_FROM = 20_000
BY_VALUE_SHARE = 8


def paired_bootstrap_ci(
    diffs: Sequence[float], level: float = 0.95, resamples: int = 10_000, seed: int = 0,
    min_pairs: int = 2,
) -> tuple[float, float]:
    """Percentile bootstrap interval of mean(diffs), from a seeded generator (NaN bounds below
    ``min_pairs`` differences: the report asks for :data:`MIN_PAIRS`).

    A resample draws n differences with replacement. Of many differences (:data:`BY_VALUE_FROM`) that take few
    distinct values, it draws instead how many times each value comes (multinomial over the values, with their
    shares as probabilities): the same resampled means in distribution, in K draws a resample instead of n —
    a million paired episodes whose rewards take a few hundred values are resampled in seconds, not minutes."""
    d = np.asarray(diffs, dtype=float)
    if d.size < max(2, min_pairs):
        return (math.nan, math.nan)
    rng = np.random.default_rng(seed)
    values, counts = np.unique(d, return_counts=True) if d.size >= BY_VALUE_FROM else (d, None)
    if counts is not None and values.size * BY_VALUE_SHARE <= d.size:
        shares = counts / d.size
        rows = max(1, BOOTSTRAP_CHUNK // values.size)
        means = np.concatenate([rng.multinomial(d.size, shares, size=min(rows, resamples - i)) @ values / d.size
                                for i in range(0, resamples, rows)])
    else:
        rows = max(1, BOOTSTRAP_CHUNK // d.size)  # resamples drawn at a time: the same draws as all at once
        means = np.concatenate([d[rng.integers(0, d.size, size=(min(rows, resamples - i), d.size))].mean(axis=1)
                                for i in range(0, resamples, rows)])
    alpha = (1.0 - level) / 2.0
    return (float(np.quantile(means, alpha)), float(np.quantile(means, 1.0 - alpha)))


def _ranks(a: np.ndarray) -> np.ndarray:
    """Average ranks (1-based) with ties sharing the mean rank."""
    order = np.argsort(a, kind="mergesort")
    ranks = np.empty(a.size, dtype=float)
    sorted_a = a[order]
    i = 0
    while i < a.size:
        j = i
        while j + 1 < a.size and sorted_a[j + 1] == sorted_a[i]:
            j += 1
        ranks[order[i : j + 1]] = (i + j) / 2.0 + 1.0
        i = j + 1
    return ranks


@dataclass(frozen=True)
class Wilcoxon:
    n: int  # non-zero differences
    w_plus: float
    p_value: float
    method: str  # exact | normal | none


def wilcoxon_signed_rank(diffs: Sequence[float]) -> Wilcoxon:
    """Two-sided Wilcoxon signed-rank test of H0: the differences are symmetric about 0."""
    d = np.asarray(diffs, dtype=float)
    d = d[np.abs(d) > 1e-12]
    n = int(d.size)
    if n == 0:
        return Wilcoxon(0, 0.0, 1.0, "none")
    ranks = _ranks(np.abs(d))
    w_plus = float(ranks[d > 0].sum())
    if n <= EXACT_MAX_N:
        # Under H0 every sign is ± with probability 1/2: count the sums of 2·rank (integers).
        doubled = np.rint(2 * ranks).astype(int)
        total = int(doubled.sum())
        counts = np.zeros(total + 1, dtype=float)
        counts[0] = 1.0
        for r in doubled:
            counts[r:] = counts[r:] + counts[: total + 1 - r].copy()
        probs = counts / counts.sum()
        w2 = round(2 * w_plus)
        mean2 = total / 2.0
        dev = abs(w2 - mean2)
        support = np.arange(total + 1)
        p = float(probs[np.abs(support - mean2) >= dev - 1e-9].sum())
        return Wilcoxon(n, w_plus, min(1.0, p), "exact")
    mean = n * (n + 1) / 4.0
    _, tie_counts = np.unique(np.abs(d), return_counts=True)
    var = n * (n + 1) * (2 * n + 1) / 24.0 - float(((tie_counts**3) - tie_counts).sum()) / 48.0
    if var <= 0:
        return Wilcoxon(n, w_plus, 1.0, "normal")
    z = (abs(w_plus - mean) - 0.5) / math.sqrt(var)
    p = math.erfc(max(z, 0.0) / math.sqrt(2.0))
    return Wilcoxon(n, w_plus, min(1.0, p), "normal")
