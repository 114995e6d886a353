"""Error bars for time averages of correlated frames: autocorrelation time and block averaging.

Every profile field is a *ratio estimator* R = ΣX / ΣD over time bins (a velocity is Σ m v / Σ m,
a density Σ N / Σ area, ...). Its error comes from blocks of consecutive bins that are long
compared with the measured integrated autocorrelation time τ_int of the residual series
r_b = X_b − R D_b, so blocks are close to independent: the block length is
b = 1 + ceil(block_factor · (2τ_int − 1)) bins, one bin for uncorrelated data, and for an AR(1)
series about block_factor · 2τ_int, where the variance lost to the correlation between
neighbouring blocks is about 1/block_factor (10% for the default 5 after Flyvbjerg & Petersen's
analysis). Then the delta-method (cluster-sampling) variance of a ratio,

    Var(R) = n_B / (n_B − 1) · Σ_B (X_B − R D_B)² / (Σ_B D_B)²,

is summed over blocks B (unequal blocks, e.g. a last partial block, or layers that are empty in
some frames, are handled by the weights D_B).

τ_int is estimated with Sokal's automatic window (the smallest W with W ≥ c τ_int(W), c = 5),
from the FFT autocovariance. References: A. Sokal, "Monte Carlo methods in statistical
mechanics" (1996); H. Flyvbjerg & H. G. Petersen, J. Chem. Phys. 91, 461 (1989).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

#: Sokal's window constant: the window stops at W >= SOKAL_C * tau_int(W)
SOKAL_C = 5.0


def integrated_autocorrelation_time(series: np.ndarray) -> np.ndarray:
    """τ_int = 1/2 + Σ_{t=1}^{W} ρ(t) for each column of ``series`` (n, k), in units of rows.

    Uncorrelated data give 1/2 (so the variance of the mean is 2 τ_int σ²/n = σ²/n). A constant
    column, or one shorter than 2 rows, gives 1/2. Anticorrelated data are clipped at 1/2, which
    keeps the error bar conservative.
    """
    x = np.asarray(series, float)
    if x.ndim == 1:
        x = x[:, None]
    n, k = x.shape
    tau = np.full(k, 0.5)
    if n < 2:
        return tau
    x = x - x.mean(axis=0)
    size = 1 << int(2 * n - 1).bit_length()  # zero padding: linear, not circular, correlation
    spec = np.fft.rfft(x, n=size, axis=0)
    acov = np.fft.irfft(spec * np.conj(spec), n=size, axis=0)[:n]
    var0 = acov[0]
    # a column that is constant to round-off has no correlation to measure
    live = var0 > 1e-300
    for j in np.flatnonzero(live):
        rho = acov[1:, j] / var0[j]
        cumulative = 0.5 + np.cumsum(rho)
        window = np.arange(1, n)
        stop = np.flatnonzero(window >= SOKAL_C * cumulative)
        t = cumulative[stop[0]] if stop.size else cumulative[-1]
        tau[j] = max(0.5, float(t))
    return tau


def block_length_for(tau: float, block_factor: float) -> int:
    """Bins per block for integrated autocorrelation time ``tau`` (bins)."""
    return 1 + int(np.ceil(block_factor * max(0.0, 2.0 * tau - 1.0) - 1e-9))


@dataclass
class RatioStats:
    """Per-layer result of :func:`ratio_estimate`. Arrays have one entry per column."""

    mean: np.ndarray
    stderr: np.ndarray
    count: np.ndarray  # effective number of independent samples (0 = no data)
    tau: np.ndarray  # integrated autocorrelation time, in bins
    block_length: np.ndarray  # bins per block
    n_blocks: np.ndarray  # blocks that carried data


def kish_effective_size(weights: np.ndarray) -> np.ndarray:
    """(Σ w)² / Σ w² per column: n for equal weights, 1 when one row holds all the weight."""
    w = np.asarray(weights, float)
    s1 = w.sum(axis=0)
    s2 = (w * w).sum(axis=0)
    return np.divide(s1 * s1, s2, out=np.zeros_like(s1), where=s2 > 0)


def ratio_estimate(
    numerator: np.ndarray, denominator: np.ndarray, block_factor: float
) -> RatioStats:
    """R = ΣX/ΣD per column with a block-averaged standard error.

    ``numerator`` and ``denominator`` are (n_bins, k) (the denominator may be (n_bins, 1)).
    Columns whose denominator sums to zero are empty: mean and stderr NaN, count 0. Where fewer
    than two blocks carry data the standard error is unknown (NaN), never a fake zero.
    """
    x = np.asarray(numerator, float)
    d = np.broadcast_to(np.asarray(denominator, float), x.shape)
    n, k = x.shape
    dsum = d.sum(axis=0)
    has = dsum > 0
    mean = np.full(k, np.nan)
    np.divide(x.sum(axis=0), dsum, out=mean, where=has)
    stderr = np.full(k, np.nan)
    count = np.zeros(k)
    tau = np.full(k, 0.5)
    block_length = np.ones(k, dtype=np.int64)
    n_blocks = np.zeros(k, dtype=np.int64)
    if not has.any():
        return RatioStats(mean, stderr, count, tau, block_length, n_blocks)
    cols = np.flatnonzero(has)
    resid = x[:, cols] - mean[cols] * d[:, cols]
    tau[cols] = integrated_autocorrelation_time(resid)
    count[cols] = kish_effective_size(d[:, cols]) / (2.0 * tau[cols])
    for j, col in enumerate(cols):
        b = block_length_for(tau[col], block_factor)
        block_length[col] = b
        starts = np.arange(0, n, b)
        rb = np.add.reduceat(resid[:, j], starts)
        db = np.add.reduceat(d[:, col], starts)
        used = db > 0
        nb = int(used.sum())
        n_blocks[col] = nb
        if nb >= 2:
            var = nb / (nb - 1) * float(np.sum(rb[used] ** 2)) / float(dsum[col]) ** 2
            stderr[col] = np.sqrt(var)
    return RatioStats(mean, stderr, count, tau, block_length, n_blocks)


def ratio_covariance(
    estimates: list[tuple[np.ndarray, np.ndarray, RatioStats]],
) -> tuple[np.ndarray, int, int]:
    """Covariance between the columns of several ratio estimators, from common time blocks.

    ``estimates`` holds ``(numerator, denominator, stats)`` per field, each (n_bins, k), with
    ``stats`` from :func:`ratio_estimate`. All columns are cut into the same blocks, whose
    length is the median of the columns' own block lengths (those range over an order of
    magnitude between layers, and the longest would leave a dozen blocks); the block sums of
    the residuals r = X − R D give the correlation ρ_ab of each pair, and the covariance is
    σ_a σ_b ρ_ab with σ each column's own block-averaged standard error (so its diagonal is
    exactly the reported stderr²). Columns without data or without an error get NaN
    rows and columns. Returns ``(covariance, n_blocks, block_length)``; with n_blocks blocks the
    sample correlation has rank ≤ n_blocks − 1, so a consumer regularises it
    (:func:`granflow.fitting.regularised_covariance`).
    """
    residuals, errors, lengths = [], [], []
    for x, d, st in estimates:
        x = np.asarray(x, float)
        d = np.broadcast_to(np.asarray(d, float), x.shape)
        has = np.isfinite(st.mean)
        mean = np.where(has, st.mean, 0.0)
        residuals.append(np.where(has, x - mean * d, 0.0))
        errors.append(np.where(has, st.stderr, np.nan))
        lengths.append(st.block_length[has])
    r = np.concatenate(residuals, axis=1)
    sigma = np.concatenate(errors)
    n = r.shape[0]
    used = np.concatenate(lengths)
    b = int(np.ceil(np.median(used))) if used.size else 1
    rb = np.add.reduceat(r, np.arange(0, n, b), axis=0) if n else np.zeros((0, r.shape[1]))
    n_blocks = int(rb.shape[0])
    s = rb.T @ rb
    scale = np.sqrt(np.diag(s))
    with np.errstate(divide="ignore", invalid="ignore"):
        corr = s / np.outer(scale, scale)
    good = np.isfinite(sigma) & (scale > 0)
    cov = np.outer(sigma, sigma) * corr
    cov[~good, :] = np.nan
    cov[:, ~good] = np.nan
    return cov, n_blocks, b
