"""The modal fit of a measured FRF (a file, no time record): :func:`fit_frf`.

The fit needs a starting model, which :func:`workbench.fit.fit_dataset` takes from the ORT
subspace estimate of time data. An FRF has none, so :func:`periodic_equivalent` builds the
noise-free periodic record that has exactly this response at its lines: ``m`` open-loop
experiments, experiment ``j`` a multisine on input ``j`` alone with unit amplitude at every
line, its output ``G(:, j)`` at those lines (the inverse DFT of both). The subspace estimate of
that record (``method="periodic"``) is the start; both fits then run on the FRF itself: the
SML fit when it carries the line spectra and a noise covariance (an LPM or a periodic
estimate), else the output error weighted by its variance (an analyser's FRF with its
variance, or a robust BLA, weighted by the total variance). An FRF without variance is fitted
by the relative error (weights ``1 / |G|^2``) and its standard deviations are set to NaN: there
is nothing to scale them by.

The lines must lie on a DFT grid ``k fs / N`` for the record: a workbench estimate's do
(``frf.period``, ``frf.lines``); an imported FRF's are put on the nearest line of a grid eight
times finer than its closest spacing (a note says how far they moved; only the start sees that).
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np

from ..data import Dataset
from ..errors import FitError
from .dataset import DatasetFit, fit_dataset

__all__ = ["periodic_equivalent", "fit_frf", "MAX_EQUIVALENT_PERIOD"]

#: Longest period (samples) of :func:`periodic_equivalent`'s record.
MAX_EQUIVALENT_PERIOD = 1 << 16


def _grid(frf) -> tuple[int, np.ndarray, str]:
    """``(N, k, note)``: the period and the lines of the equivalent record."""
    fs = float(frf.fs)
    period, lines = int(getattr(frf, "period", 0) or 0), np.asarray(getattr(frf, "lines", ()), int)
    if period > 0 and lines.size == frf.f_hz.size and np.allclose(lines * fs / period, frf.f_hz, rtol=1e-9):
        g = math.gcd(period, *lines.tolist())
        if period // g <= MAX_EQUIVALENT_PERIOD:
            return period // g, lines // g, ""
    f = np.asarray(frf.f_hz, float)
    spacing = np.min(np.diff(f)) if f.size > 1 else f[0]
    N = int(min(max(np.ceil(8 * fs / spacing), 16), MAX_EQUIVALENT_PERIOD))
    k = np.rint(f * N / fs).astype(int)
    if np.any(np.diff(k) <= 0) or k[0] < 1 or k[-1] >= N / 2:
        raise FitError(f"frf.f_hz: the lines do not fit on a DFT grid of at most {MAX_EQUIVALENT_PERIOD} samples at "
                       f"fs = {fs:g} Hz (closest spacing {spacing:.3g} Hz)")
    moved = float(np.max(np.abs(k * fs / N - f) / f))
    if moved < 1e-12:
        return N, k, ""
    return N, k, (f"start: the FRF's lines put on the grid fs/{N} for the subspace estimate (moved by up to "
                  f"{moved:.2g} relative; the fits use the exact frequencies)")


#: Lines whose relative standard deviation ``||std(G)||_F / ||G||_F`` exceeds this are left out
#: of the periodic equivalent (the start only; the fits weight every line by its variance).
START_MAX_REL_STD = 0.3


def _reliable_lines(frf):
    """``frf`` without its noise-dominated lines (when it has a variance), and a note."""
    var = np.asarray(frf.var, float)
    if not np.all(np.isfinite(var)):
        return frf, ""
    rel = np.sqrt(var.sum(axis=(1, 2)) / np.maximum(np.sum(np.abs(np.asarray(frf.G)) ** 2, axis=(1, 2)), 1e-300))
    keep = rel <= START_MAX_REL_STD
    if np.all(keep) or np.sum(keep) < 8:
        return frf, ""
    sub = {"f_hz": np.asarray(frf.f_hz)[keep], "G": np.asarray(frf.G)[keep], "var": var[keep]}
    if getattr(frf, "lines", None) is not None and np.size(frf.lines) == keep.size:
        sub["lines"] = np.asarray(frf.lines)[keep]
    return dataclasses.replace(frf, **sub), (f"start: {int(np.sum(~keep))} of {keep.size} lines with a relative "
                                            f"standard deviation above {START_MAX_REL_STD:g} left out of the "
                                            "subspace estimate")


def periodic_equivalent(frf) -> tuple[Dataset, str]:
    """The noise-free periodic open-loop record whose response at its lines is ``frf.G``.

    Returns the dataset (``m`` experiments of two periods, ``r = u``) and a note (empty when
    the lines were on a grid already). See the module docstring.
    """
    if not getattr(frf, "fs", 0):
        raise FitError("frf.fs: the fit's structure is sampled (ZOH at the sample rate); a continuous-time FRF "
                       "needs the sample rate it will be used at (load_frf(..., fs=), --fs)")
    frf, dropped = _reliable_lines(frf)
    N, k, note = _grid(frf)
    if dropped:
        note = "; ".join(x for x in (note, dropped) if x)
    G = np.asarray(frf.G)
    l, m = G.shape[1:]
    n_bins = N // 2 + 1
    U = np.zeros((m, n_bins, m), complex)
    Y = np.zeros((m, n_bins, l), complex)
    for j in range(m):
        U[j, k, j] = N / 2
        Y[j, k, :] = G[:, :, j] * (N / 2)
    u = np.fft.irfft(U, n=N, axis=1)
    y = np.fft.irfft(Y, n=N, axis=1)
    u, y = np.concatenate([u, u], axis=1), np.concatenate([y, y], axis=1)
    ds = Dataset.open_loop(frf.fs, u, y, period=N, input_names=list(frf.input_names),
                           output_names=list(frf.output_names),
                           metadata={"transient_periods": 0, "source": "periodic equivalent of an FRF"})
    return ds, note


def fit_frf(frf, **options) -> DatasetFit:
    """Fit the modal model to a measured FRF (see the module docstring).

    Parameters
    ----------
    frf : FRF
        E.g. from :func:`workbench.frf_files.load_frf` or :func:`workbench.frf_methods.estimate_frf_auto`;
        ``fs > 0``.
    **options
        :func:`workbench.fit.fit_dataset`'s keywords (``order``, ``options``, ``settings``,
        ``rigid``, ``refine``...); ``identify_options`` default to ``{"method": "periodic"}``.

    Returns
    -------
    DatasetFit
        ``frf`` the FRF fitted (its weights), ``start_notes`` with the notes of this step; with
        no variance in ``frf`` the result's standard deviations are NaN.
    """
    ds, note = periodic_equivalent(frf)
    known = bool(np.all(np.isfinite(np.asarray(frf.var, float))))
    target = frf
    if not known:
        G = np.asarray(frf.G)
        scale = np.abs(G) ** 2
        floor = 1e-12 * float(np.max(scale)) if np.max(scale) > 0 else 1.0
        target = dataclasses.replace(frf, var=np.maximum(scale, floor))
    if options.get("identified") is None:
        ident = dict(options.pop("identify_options", None) or {})
        ident.setdefault("method", "periodic")
        options["identify_options"] = ident
    out = fit_dataset(ds, frf=target, **options)
    notes = ([note] if note else []) + list(out.start_notes)
    result = out.result
    if not known:
        notes.append("sigmas: not available (the FRF has no variance; fitted by the relative error 1/|G|^2)")
        result = dataclasses.replace(result, std={k: np.full_like(np.asarray(v, float), np.nan)
                                                  for k, v in result.std.items()})
    return dataclasses.replace(out, result=result, start_notes=tuple(notes), frf=frf if known else target)
