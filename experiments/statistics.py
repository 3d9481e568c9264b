"""experiments/statistics.py: the statistics every ledger and table uses, on one value per seed:
the bootstrap interval of a mean (bootstrap_ci, stat) and of a difference or ratio of two means
(bootstrap_diff_ci), the two-sided permutation test (permutation_p) and the smallest p it can give
(smallest_p), and Holm's step-down correction (holm). Plain numbers in, numbers out: it reads no
record and imports nothing of the package.
"""

import itertools
import math

import numpy as np


def bootstrap_ci(x, n=10_000, seed=0):
    """95 % percentile bootstrap interval of the mean of x (x: one value per seed)."""
    x = np.asarray(x, float)
    if len(x) < 2:
        return (np.nan, np.nan)
    means = x[np.random.default_rng(seed).integers(0, len(x), (n, len(x)))].mean(1)
    return tuple(float(v) for v in np.percentile(means, [2.5, 97.5]))


def permutation_p(a, b, n=20_000, seed=0):
    """Two-sided permutation test of equal means of a and b (per-seed values): exact over
    every split of the pooled values when there are at most n splits, else n random ones and
    the observed split (so p >= 1 / (n + 1), never 0)."""
    a, b = np.asarray(a, float), np.asarray(b, float)
    if not len(a) or not len(b):
        return np.nan
    pool, k = np.concatenate([a, b]), len(a)
    if math.comb(len(pool), k) <= n:
        picks = np.array(list(itertools.combinations(range(len(pool)), k)))
    else:
        picks = np.vstack(
            [np.arange(k), np.argsort(np.random.default_rng(seed).random((n, len(pool))), 1)[:, :k]]
        )
    mask = np.zeros((len(picks), len(pool)), bool)
    mask[np.arange(len(picks))[:, None], picks] = True
    diff = (mask @ pool) / k - (~mask @ pool) / (len(pool) - k)
    return float(np.mean(np.abs(diff) >= abs(a.mean() - b.mean()) - 1e-12))


def bootstrap_diff_ci(a, b, n=10_000, seed=0, relative=False):
    """95 % percentile bootstrap interval of mean(a) - mean(b) (a, b: one value per seed
    each, resampled independently), or with relative of 100 (mean(a) / mean(b) - 1) %;
    (nan, nan) with fewer than two seeds on a side."""
    a, b = np.asarray(a, float), np.asarray(b, float)
    if len(a) < 2 or len(b) < 2:
        return (np.nan, np.nan)
    rng = np.random.default_rng(seed)
    ma, mb = (
        a[rng.integers(0, len(a), (n, len(a)))].mean(1),
        b[rng.integers(0, len(b), (n, len(b)))].mean(1),
    )
    return tuple(
        float(v) for v in np.percentile(100 * (ma / mb - 1) if relative else ma - mb, [2.5, 97.5])
    )


def holm(pvalues):
    """Holm's step-down adjusted p-values, in the order given: the k-th smallest of the m
    finite p-values times (m - k + 1), never below an adjusted smaller one, at most 1; a
    NaN (no test) stays NaN and does not count in m."""
    p = np.asarray(pvalues, float)
    idx = np.flatnonzero(~np.isnan(p))
    order = idx[np.argsort(p[idx], kind="stable")]
    adjusted = np.full(len(p), np.nan)
    adjusted[order] = np.minimum(
        1.0, np.maximum.accumulate(p[order] * (len(order) - np.arange(len(order))))
    )
    return adjusted.tolist()


def smallest_p(na, nb, n=20_000):
    """The smallest p permutation_p can give for na against nb seeds: exact enumeration, the
    most extreme split(s) of C(na + nb, na), two of them when the sides are equal;
    else 1 / (n + 1)."""
    if not (na and nb):
        return np.nan
    return (
        (2 if na == nb else 1) / math.comb(na + nb, na)
        if math.comb(na + nb, na) <= n
        else 1 / (n + 1)
    )


def stat(values, scale=1.0):
    """(mean, CI low, CI high) of per-seed values, None values left out; None if empty."""
    x = np.array([v for v in values if v is not None], float) * scale
    return (float(x.mean()),) + bootstrap_ci(x) if len(x) else None
