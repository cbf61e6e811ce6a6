"""Periodic excitation in measured records: the period, the spread between periods, a transient start.

A measured record seldom says how it repeats. A setpoint profile that a controller runs over
and over, or a multisine whose drive voltage is measured, repeats *within its noise*; a record
cut from a running machine ends inside a period; the first period of an experiment may still
carry the start-up transient. These functions find out from the data:

* :func:`period_spread`: how far the periods of a signal differ, relative to the signal;
* :func:`detect_period`: the period of a repeating signal (the smallest lag at which it
  repeats within its noise), the number of whole periods and the partial period at the end;
* :func:`detect_transient`: whether the first period of ``u``, ``y`` differs from the others by
  more than the others differ among themselves;
* :func:`prepare_periodic`: all three applied to a :class:`~workbench.data.Dataset` that has no
  period (the command line does this for every record it loads), with one note per decision.

The rules, with their constants:

* **Lag profile.** With every channel mean-free and scaled to unit rms, the normalised squared
  difference ``d(P) = sum_t |x(t + P) - x(t)|^2 / sum_t (|x(t)|^2 + |x(t + P)|^2)`` over the
  overlap (0 where ``x`` repeats with lag ``P``, about 1 where it does not, pooled over channels
  and experiments; one FFT autocorrelation). For a periodic signal with white noise of ``s`` times
  its rms, ``d(P) = s^2`` at its period.
* **Period.** Lags from where ``d`` first reaches :data:`DECORRELATED` (a slow signal is close to
  itself at small lags without repeating) up to half the record (two whole periods at least);
  the period is the smallest local minimum of ``d`` within :data:`HARMONIC_FACTOR` of the
  deepest one (the multiples of the period are as deep), accepted when
  ``sqrt(d) <=`` :data:`MAX_SPREAD`.
* **Transient.** The first period's distance from the mean of the others, per sample and scaled by
  ``1 + 1 / K`` (``K`` other periods), over the pooled variance among the others: above
  :data:`TRANSIENT_RATIO` it is a transient. Needs at least three periods.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import numpy as np

from .errors import DatasetError

__all__ = ["PeriodDetection", "is_periodic", "TransientCheck", "period_spread", "detect_period", "detect_transient",
           "prepare_periodic", "MAX_SPREAD", "DECORRELATED", "HARMONIC_FACTOR", "TRANSIENT_RATIO"]

#: A signal repeats when its periods differ by at most this fraction of its rms (the rms of a
#: period's deviation from the period mean over the rms of the mean-free signal): a measured
#: drive voltage repeats to about 1e-4, a setpoint exactly.
MAX_SPREAD = 0.05
#: ``d(P)`` a signal must reach before a lag can be its period (1 for uncorrelated samples).
DECORRELATED = 0.5
#: The period is the smallest local minimum of ``d`` at most this many times the deepest one.
HARMONIC_FACTOR = 4.0
#: The first period is a transient when its distance from the other periods' mean is this many
#: times what their own spread predicts (1 for a period like the others).
TRANSIENT_RATIO = 3.0


@dataclass(frozen=True)
class PeriodDetection:
    """What :func:`detect_period` found.

    Attributes
    ----------
    period : int
        Samples per period.
    n_periods : int
        Whole periods in the record.
    partial : int
        Samples after the last whole period (``n_samples - n_periods * period``).
    spread : float
        Relative spread between the whole periods (:func:`period_spread`).
    depth : float
        ``d(period)`` of the lag profile (see the module docstring).
    """

    period: int
    n_periods: int
    partial: int
    spread: float
    depth: float


@dataclass(frozen=True)
class TransientCheck:
    """What :func:`detect_transient` found: ``ratio`` (1 for a first period like the others),
    ``transient`` (``ratio >`` the threshold) and the number of periods compared."""

    ratio: float
    transient: bool
    n_periods: int


def _as3d(x, name: str) -> np.ndarray:
    a = np.asarray(x, float)
    if a.ndim == 1:
        a = a[None, :, None]
    elif a.ndim == 2:
        a = a[None]
    if a.ndim != 3 or a.shape[1] == 0:
        raise DatasetError(f"{name}: expected a signal (n_samples,), (n_samples, n) or (n_exp, n_samples, n), "
                           f"got shape {np.shape(x)}")
    if not np.all(np.isfinite(a)):
        raise DatasetError(f"{name}: expected finite values")
    return a


def _normalised(x: np.ndarray) -> np.ndarray:
    """Mean-free per experiment and channel, unit rms per channel (a constant channel is zero)."""
    x = x - x.mean(axis=1, keepdims=True)
    rms = np.sqrt(np.mean(x**2, axis=(0, 1)))
    return x / np.where(rms > 0, rms, 1.0)


def period_spread(x, period: int) -> float:
    """Relative spread between the whole periods of ``x``: the rms of each period's deviation
    from the period mean over the rms of the mean-free period mean (the largest over channels).

    ``x`` is ``(n_samples,)``, ``(n_samples, n)`` or ``(n_exp, n_samples, n)``; samples after the
    last whole period are ignored. 0 for an exactly periodic signal.

    Examples
    --------
    >>> t = np.arange(400)
    >>> x = np.sin(2 * np.pi * t / 100)
    >>> period_spread(x, 100) < 1e-12
    True
    >>> noisy = x + 1e-3 * np.random.default_rng(0).standard_normal(400)
    >>> round(float(period_spread(noisy, 100) / (1e-3 / np.sqrt(0.5))), 1)
    1.0
    """
    a = _as3d(x, "x")
    E, n, c = a.shape
    if not (isinstance(period, (int, np.integer)) and 0 < period <= n // 2):
        raise DatasetError(f"period: expected an integer in [1, {n // 2}] (two whole periods of {n} samples), "
                           f"got {period!r}")
    P = n // period
    blocks = a[:, : P * period].reshape(E, P, period, c)
    mean = blocks.mean(axis=1)
    dev = np.sqrt(np.mean((blocks - mean[:, None]) ** 2, axis=(0, 1, 2)) * P / (P - 1))
    size = np.sqrt(np.mean((mean - mean.mean(axis=1, keepdims=True)) ** 2, axis=(0, 1)))
    with np.errstate(divide="ignore", invalid="ignore"):
        ratio = np.where(size > 0, dev / np.where(size > 0, size, 1.0), np.where(dev > 0, np.inf, 0.0))
    return float(ratio.max())


def lag_profile(x, max_lag: int | None = None) -> np.ndarray:
    """``d(P)`` for ``P = 0 .. max_lag`` (default half the record), see the module docstring."""
    a = _normalised(_as3d(x, "x"))
    E, n, c = a.shape
    max_lag = n // 2 if max_lag is None else int(max_lag)
    nfft = 1 << int(np.ceil(np.log2(2 * n)))
    F = np.fft.rfft(a, nfft, axis=1)
    R = np.fft.irfft(np.abs(F) ** 2, nfft, axis=1)[:, : max_lag + 1].sum(axis=(0, 2))
    s2 = (a**2).sum(axis=(0, 2))
    cs = np.concatenate([[0.0], np.cumsum(s2)])
    lags = np.arange(max_lag + 1)
    head = cs[n - lags]              # sum over t < n - P of x(t)^2
    tail = cs[n] - cs[lags]          # sum over t >= P
    den = head + tail
    with np.errstate(divide="ignore", invalid="ignore"):
        d = np.where(den > 0, (den - 2 * R) / np.where(den > 0, den, 1.0), 1.0)
    return np.clip(d, 0.0, 2.0)


def detect_period(x, *, max_spread: float = MAX_SPREAD, min_periods: int = 2) -> PeriodDetection | None:
    """The period of a repeating signal, or None if it does not repeat (see the module docstring).

    Parameters
    ----------
    x : array_like
        ``(n_samples,)``, ``(n_samples, n)`` or ``(n_exp, n_samples, n)``: the excitation (e.g. a
        setpoint profile or a measured drive voltage).
    max_spread : float
        Largest relative spread between periods that still counts as repeating.
    min_periods : int
        Whole periods the record must hold (at least 2).

    Returns
    -------
    PeriodDetection or None

    Examples
    --------
    >>> t = np.arange(1000)
    >>> x = np.where(t % 240 < 100, 1.0, -0.5) + np.sin(2 * np.pi * t / 240)
    >>> found = detect_period(x)
    >>> found.period, found.n_periods, found.partial
    (240, 4, 40)
    >>> detect_period(np.random.default_rng(0).standard_normal(1000)) is None
    True
    """
    a = _as3d(x, "x")
    n = a.shape[1]
    if int(min_periods) < 2:
        raise DatasetError(f"min_periods: expected at least 2, got {min_periods!r}")
    max_lag = n // int(min_periods)
    if max_lag < 2 or not np.any(np.ptp(a, axis=1) > 0):
        return None
    d = lag_profile(a, max_lag)
    above = np.flatnonzero(d >= DECORRELATED)
    if above.size == 0:
        return None
    q0 = int(above[0])
    if q0 >= max_lag:
        return None
    seg = d[q0: max_lag + 1]
    inner = np.r_[False, (seg[1:-1] <= seg[:-2]) & (seg[1:-1] <= seg[2:]), seg[-1] <= seg[-2]] if seg.size > 2 \
        else np.zeros(seg.size, bool)
    minima = np.flatnonzero(inner) + q0
    if minima.size == 0:
        return None
    deepest = float(d[minima].min())
    if np.sqrt(deepest) > max_spread:
        return None
    period = int(minima[np.flatnonzero(d[minima] <= HARMONIC_FACTOR * deepest + 1e-14)[0]])
    n_periods = n // period
    return PeriodDetection(period=period, n_periods=n_periods, partial=n - n_periods * period,
                           spread=period_spread(a, period), depth=float(d[period]))


def detect_transient(u, y, period: int, *, ratio: float = TRANSIENT_RATIO) -> TransientCheck | None:
    """Whether the first period of ``u`` and ``y`` is a transient (None with fewer than 3 periods).

    Each channel is scaled by its own period-to-period spread; the first period's mean squared
    distance from the mean of the others, divided by ``1 + 1/K``, over the pooled variance among
    the ``K`` others is the ratio (about 1 when the first period is like the others).

    Examples
    --------
    >>> rng = np.random.default_rng(1)
    >>> t = np.arange(500)
    >>> y = np.sin(2 * np.pi * t / 100)[:, None] + 0.01 * rng.standard_normal((500, 1))
    >>> detect_transient(y, y, 100).transient
    False
    >>> y[:100] += np.exp(-t[:100] / 20.0)[:, None]
    >>> detect_transient(y, y, 100).transient
    True
    """
    z = np.concatenate([_as3d(u, "u"), _as3d(y, "y")], axis=2)
    E, n, c = z.shape
    P = n // period if period > 0 else 0
    if P < 3:
        return None
    blocks = z[:, : P * period].reshape(E, P, period, c)
    first, rest = blocks[:, 0], blocks[:, 1:]
    K = P - 1
    mean = rest.mean(axis=1)
    var = np.sum((rest - mean[:, None]) ** 2, axis=(0, 1, 2)) / (E * (K - 1) * period)  # per channel
    dist = np.sum((first - mean) ** 2, axis=(0, 1)) / (E * period) / (1 + 1 / K)
    ok = var > 0
    if not np.any(ok):
        r = 1.0 if not np.any(dist > 0) else np.inf
    else:
        r = float(np.mean(dist[ok] / var[ok]))
    return TransientCheck(ratio=r, transient=bool(r > ratio), n_periods=P)


def prepare_periodic(ds, *, detect: bool = True):
    """A dataset ready for the periodic methods, and one note per decision.

    * ``ds.period == 0`` and ``detect``: the period of ``r`` is detected (:func:`detect_period`);
      the samples after the last whole period are dropped, ``metadata["period_detection"]``
      records what was found.
    * without ``metadata["transient_periods"]`` and with at least three periods, the first
      period is dropped only when it is a transient (:func:`detect_transient`):
      ``metadata["transient_periods"]`` is set to 1 or 0 with a note.

    Parameters
    ----------
    ds : Dataset
    detect : bool
        Detect the period of a non-periodic dataset.

    Returns
    -------
    (Dataset, list of str)
    """
    notes: list[str] = []
    md = dict(ds.metadata)
    if ds.period == 0 and detect:
        found = detect_period(ds.r)
        if found is None:
            return ds, notes
        n_keep = found.n_periods * found.period
        md["period_detection"] = dataclasses.asdict(found)
        notes.append(
            f"period: {found.period} samples ({found.period / ds.fs:.6g} s) detected in r "
            f"({', '.join(ds.reference_names)}): {ds.n_samples / found.period:.4g} periods, spread between periods "
            f"{found.spread:.2g} of r's rms"
            + (f"; the partial last period ({found.partial} samples) dropped" if found.partial else "")
            + " (give --period 0 to treat the record as not periodic)")
        ds = ds.replace(r=ds.r[:, :n_keep], u=ds.u[:, :n_keep], y=ds.y[:, :n_keep], period=found.period, metadata=md)
    if ds.period > 0 and "transient_periods" not in md:
        check = detect_transient(ds.u, ds.y, ds.period)
        if check is not None:
            md["transient_periods"] = int(check.transient)
            if check.transient:
                notes.append(f"transient: the first period differs from the other {check.n_periods - 1} by "
                             f"{check.ratio:.3g} times their own spread (> {TRANSIENT_RATIO:g}): dropped")
            else:
                notes.append(f"transient: none detected (the first period differs from the other "
                             f"{check.n_periods - 1} by {check.ratio:.3g} times their own spread, <= "
                             f"{TRANSIENT_RATIO:g}): all {check.n_periods} periods used")
            ds = ds.replace(metadata=md)
    return ds, notes


def is_periodic(r: np.ndarray, period: int, max_spread: float = MAX_SPREAD) -> bool:
    """Whether ``r`` (n_exp, n, channels) repeats with ``period`` samples, at least twice: exactly,
    or within its noise (a spread between periods of at most ``max_spread`` of its rms,
    :func:`period_spread`; the periodic methods average the periods)."""
    r = np.asarray(r)
    n = r.shape[1]
    if period <= 0 or n < 2 * period:
        return False
    k = n // period
    blocks = r[:, : k * period].reshape(r.shape[0], k, period, r.shape[2])
    scale = max(float(np.max(np.abs(r))), 1e-300)
    if np.max(np.abs(blocks - blocks[:, :1])) <= 1e-9 * scale:
        return True
    return bool(period_spread(r, int(period)) <= max_spread)
