"""Nonparametric MIMO frequency response from periodic multi-experiment data.

For a periodic dataset with ``n_exp >= m`` experiments (the orthogonal multisine design of
:mod:`workbench.excitation`), :func:`estimate_frf`

1. drops the transient period(s) and takes the DFT of every remaining period;
2. finds the excited lines from the spectrum of ``r`` relative to its own noise (bins whose
   period mean stands :data:`EXCITED_SNR` above its period-to-period spread, and above
   ``threshold`` times the largest amplitude; :func:`excited_lines`);
3. averages ``U`` and ``Y`` over the ``P`` periods and solves ``G = Y U^-1`` at every
   excited line (``U`` is ``m x n_exp``: one column per experiment; least squares when
   ``n_exp > m``). This is the *closed-loop* estimate: it uses the measured plant input,
   so the controller does not enter, and it is consistent for noise on ``y``;
4. propagates the period-to-period spread: with ``dU_p``, ``dY_p`` the deviations of one
   period from the mean, the residual ``e_p = dY_p - G dU_p`` has a sample covariance
   ``C_j`` per experiment; the mean over ``P`` periods has ``C_j / P``, and
   ``G = Y W`` (``W = U^-1``) gives ``var(G_ab) = sum_j |W_jb|^2 C_j[a, a] / P``
   (full covariance of ``vec(G)`` on request);
5. reports, on the non-excited odd (detection) and even lines inside the band, the output
   level ``|mean Y|^2`` against the noise floor ``var(mean Y)``: about 1 for a linear system,
   well above 1 where nonlinear distortion appears;
6. keeps, for the errors-in-variables fit (:func:`workbench.fit.sml.fit_sml`), the period
   means ``Y_lines``, ``U_lines`` at the excited lines and the joint noise covariance of the
   stacked spectrum ``Z = [Y; U]`` of one period, ``C_Z = sum_j sum_p dZ_jp dZ_jp^H / nu``
   with ``nu = n_exp (P - 1)``: pooled over the experiments, because in a linear loop the
   noise does not depend on the excitation and one experiment's ``P - 1`` degrees of freedom
   are too few to invert it (``P - 1 < l`` in a typical 6-DOF record). The small-sample
   correction this sample covariance needs is stated where it is used (``docs/fit.md``).

``y`` and ``u`` noise are *not* assumed independent: in closed loop ``u``'s noise is the
feedback image of ``y``'s, and ``C_Z`` keeps their cross-covariance.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from ._checks import integer
from .errors import DatasetError

__all__ = ["FRF", "estimate_frf", "excited_lines", "relative_error", "U_SNR_MIN", "EXCITED_SNR", "LINES_KEY"]

#: Default threshold of :meth:`FRF.low_snr_bands_hz` (input SNR below which ``Y U^-1`` is biased
#: by more than about 10 %).
U_SNR_MIN = 3.0


@dataclass(frozen=True, eq=False)
class FRF:
    """A measured MIMO frequency response with its uncertainty and distortion levels.

    Attributes
    ----------
    f_hz : ndarray, shape (n_freq,)
        Frequencies of the excited lines in Hz.
    G : ndarray, shape (n_freq, l, m)
        Estimated response (plant input to measured output).
    var : ndarray, shape (n_freq, l, m)
        Variance of every element of ``G`` (``E|G_est - G|^2``).
    lines : ndarray of int, shape (n_freq,)
        DFT bins of the excited lines (``f = bin * fs / period``).
    detection_lines, even_lines : ndarray of int
        Non-excited odd and even bins between the lowest and the highest excited line.
    detection_level, even_level : ndarray, shape (n_det, l) / (n_even, l)
        Output power ``|mean_p Y|^2`` on those lines (mean over experiments).
    detection_floor, even_floor : ndarray, same shapes
        Noise floor there: the variance of the period mean, ``var_p(Y) / P``.
    noise_y : ndarray, shape (n_freq, l)
        Noise floor of the outputs at the excited lines (same definition).
    n_periods : int
        Periods used (after the transient).
    n_transient : int
        Periods dropped.
    fs : float
    period : int
    input_names, output_names : tuple of str
    cov : ndarray, shape (n_freq, l*m, l*m) or None
        Covariance of ``vec(G)`` (row-major ``G.reshape(l*m)``) if requested.
    Y_lines, U_lines : ndarray, shape (n_freq, l, n_exp) / (n_freq, m, n_exp), or None
        Period means of the output and input spectra at the excited lines, one column per
        experiment (``G = Y_lines U_lines^-1``).
    noise_cov : ndarray, shape (n_freq, l+m, l+m) or None
        Joint noise covariance of one period's stacked spectrum ``Z = [Y; U]`` at every
        excited line, from the period-to-period spread pooled over the experiments (see
        :func:`estimate_frf`); the period mean ``[Y_lines; U_lines]`` has ``noise_cov / n_periods``.
    noise_dof : int
        Degrees of freedom of ``noise_cov``: ``n_exp (n_periods - 1)`` (0 when absent).
    u_snr : ndarray, shape (n_freq,) or None
        SNR of the input matrix at every line: the smallest singular value of
        ``(C_uu / P)^(-1/2) U_lines`` (``C_uu`` the input block of ``noise_cov``; NaN where it
        cannot be inverted). ``G = Y U^-1`` is biased by about ``1 / u_snr^2`` relative
        (toward the inverse controller in closed loop); see :meth:`low_snr_bands_hz`.
    method : str
        How the response was obtained: ``"periodic"`` (this module), ``"lpm"`` / ``"three-point"``
        (:mod:`workbench.frf_lpm`), ``"robust-bla"`` (:mod:`workbench.frf_bla`) or ``"imported"``
        (:mod:`workbench.frf_files`). ``fs = 0`` marks a continuous-time (analogue) response.
    var_noise, var_nonlinear : ndarray, shape (n_freq, l, m), or None
        The part of ``var`` due to noise and to stochastic nonlinear distortion, where the
        estimate separates them (the robust best linear approximation).
    units : str
        Units of the response (default ``"stage units"``).
    notes : tuple of str
        What the estimate decided on its own (method, window, degrees of freedom).
    """

    f_hz: np.ndarray
    G: np.ndarray
    var: np.ndarray
    lines: np.ndarray
    detection_lines: np.ndarray
    detection_level: np.ndarray
    detection_floor: np.ndarray
    even_lines: np.ndarray
    even_level: np.ndarray
    even_floor: np.ndarray
    noise_y: np.ndarray
    n_periods: int
    n_transient: int
    fs: float
    period: int
    input_names: Sequence[str]
    output_names: Sequence[str]
    cov: np.ndarray | None = None
    Y_lines: np.ndarray | None = None
    U_lines: np.ndarray | None = None
    noise_cov: np.ndarray | None = None
    noise_dof: int = 0
    u_snr: np.ndarray | None = None
    method: str = "periodic"
    var_noise: np.ndarray | None = None
    var_nonlinear: np.ndarray | None = None
    units: str = "stage units"
    notes: tuple[str, ...] = ()

    @property
    def std(self) -> np.ndarray:
        """Standard deviation of every element of ``G``."""
        return np.sqrt(self.var)

    @property
    def detection_f_hz(self) -> np.ndarray:
        return self.detection_lines * self.fs / self.period

    @property
    def even_f_hz(self) -> np.ndarray:
        return self.even_lines * self.fs / self.period

    def low_snr_bands_hz(self, threshold: float = U_SNR_MIN) -> tuple[tuple[float, float], ...]:
        """Bands (first and last line, Hz) of consecutive lines where ``u_snr < threshold``.

        There ``G = Y U^-1`` is not to be trusted as the plant's response: its relative bias is
        about ``1 / u_snr^2`` (10 % at the default threshold 3), and its variance computed at
        ``G`` itself is too small where ``G`` has collapsed toward the inverse controller.
        Empty when ``u_snr`` is absent.
        """
        if not threshold > 0:
            raise DatasetError(f"threshold: expected an SNR > 0, got {threshold!r}")
        if self.u_snr is None:
            return ()
        low = ~(np.asarray(self.u_snr) >= threshold)
        bands, start = [], None
        for i, flag in enumerate(low):
            if flag and start is None:
                start = i
            if start is not None and (not flag or i == low.size - 1):
                stop = i if flag else i - 1
                bands.append((float(self.f_hz[start]), float(self.f_hz[stop])))
                start = None
        return tuple(bands)

    def distortion_ratio(self, even: bool = False) -> np.ndarray:
        """Level over noise floor on the detection (or even) lines, shape ``(n, l)``.

        About 1 (exponentially distributed) where only noise is present.
        """
        level, floor = (self.even_level, self.even_floor) if even else (self.detection_level, self.detection_floor)
        tiny = np.finfo(float).tiny
        return level / np.maximum(floor, tiny)

    def plot(self, model=None, **kwargs):
        """Bode magnitude grid (see :func:`workbench.plots.frf.bode_grid`)."""
        from .plots.frf import bode_grid

        return bode_grid(self, model=model, **kwargs)

    def to_control(self):
        """``control.frd`` of ``G`` at ``omega = 2 pi f_hz`` (see :func:`workbench.interop.to_control`)."""
        from .interop import to_control

        return to_control(self)


def _repeat_hint(dataset) -> str:
    """A hint when the excitation of a dataset without a period repeats ("" if it does not)."""
    from .periodicity import detect_period

    r = getattr(dataset, "r", None)
    found = detect_period(r) if r is not None and np.size(r) else None
    if found is None:
        return ""
    return (f"; r repeats every {found.period} samples ({found.n_periods} whole periods"
            + (f", {found.partial} samples after the last" if found.partial else "")
            + "): give the period, or use workbench.periodicity.prepare_periodic(dataset)")


def relative_error(G: np.ndarray, G_ref: np.ndarray, *, floor: float = 1e-300) -> np.ndarray:
    """The relative FRF error per line, ``||G - G_ref||_F / ||G_ref||_F``, shape ``(n_freq,)``.

    The one definition of the package (fit reports, modal conversion error, gap lines, the
    demo's FRF quality, the report's error figures). ``G`` and ``G_ref`` are ``(n_freq, n_out,
    n_in)``; the denominator is at least ``floor`` (a line where ``G_ref`` vanishes gives a
    large finite number, not a division by zero).

    Examples
    --------
    >>> G_ref = np.ones((2, 2, 2))
    >>> relative_error(G_ref * [[[1.0]], [[1.1]]], G_ref).round(12).tolist()
    [0.0, 0.1]
    """
    G, G_ref = np.asarray(G), np.asarray(G_ref)
    if G.shape != G_ref.shape or G.ndim != 3:
        raise DatasetError(f"G: expected the shape of G_ref (n_freq, n_out, n_in) {G_ref.shape}, got {G.shape}")
    return np.linalg.norm(G - G_ref, axis=(1, 2)) / np.maximum(np.linalg.norm(G_ref, axis=(1, 2)), floor)


#: A bin of a measured excitation is excited when the power of its period mean is this many times
#: the noise floor of that mean (its period-to-period variance divided by the periods): 20 dB. A
#: bin without excitation has a ratio of about 1 (F-distributed: above 100 with probability
#: ``(1 + 100 / (P - 1))^-(P - 1)``, 5e-9 for 8 periods); the lines of a multisine measured with
#: a 1e-3 noise are above 1e6.
EXCITED_SNR = 100.0


def excited_lines(r_spectrum: np.ndarray, threshold: float = 1e-8, *, periods: np.ndarray | None = None,
                  snr: float = EXCITED_SNR, band_hz: tuple[float, float] | None = None,
                  bin_hz: float | None = None) -> np.ndarray:
    """Bins excited in ``r_spectrum`` ``(..., n_bins, n_r)`` (one-sided, DC and Nyquist excluded).

    The rule, relative to the excitation's own spectrum: a bin is excited if any channel's
    amplitude exceeds ``threshold`` times the largest (a numerically non-zero line) and, when
    ``periods`` (the spectra of the single periods, ``(n_exp, P, n_bins, n_r)``, ``P >= 2``) are
    given, the power of the period mean exceeds ``snr`` times its noise floor
    ``sum_p |R_p - mean|^2 / (P (P - 1))`` in that channel (:data:`EXCITED_SNR`). A noise-free
    excitation (no spread) keeps every non-zero line; a measured one keeps the lines that stand
    out of its own noise. With one period per experiment (``P = 1``, realizations) the floor
    is the median bin power of the period (mean over the experiments), which holds while fewer
    than half of the bins are excited (``band_hz`` otherwise). ``band_hz`` (with ``bin_hz``,
    the bin spacing) keeps only the bins in that band (both edges included).

    Examples
    --------
    >>> rng = np.random.default_rng(0)
    >>> R = np.zeros((1, 3, 9, 1), complex); R[:, :, 2:5] = 10.0
    >>> R = R + 0.01 * rng.standard_normal(R.shape)        # three periods of a measured r
    >>> excited_lines(R.mean(axis=1), periods=R).tolist(), excited_lines(R.mean(axis=1)).size
    ([2, 3, 4], 8)
    """
    if not (np.isfinite(snr) and snr >= 0):
        raise DatasetError(f"snr: expected a power ratio >= 0 for the excited lines, got {snr!r}")
    if not (np.isfinite(threshold) and 0 <= threshold < 1):
        raise DatasetError(f"threshold: expected a relative amplitude in [0, 1) for the excited lines, got "
                           f"{threshold!r}")
    amp = np.abs(r_spectrum).reshape(-1, r_spectrum.shape[-2], r_spectrum.shape[-1]).max(axis=(0, 2))
    amp[0] = 0.0
    top = amp.max()
    if top == 0:
        raise DatasetError("r: expected a periodic excitation, got an all-zero r")
    keep = amp > threshold * top
    if periods is not None and periods.shape[-3] == 1:
        # one period (realizations): the floor is the median bin power, valid while fewer than half
        # of the bins are excited
        power = np.mean(np.abs(periods[..., 0, :, :]) ** 2, axis=tuple(range(periods.ndim - 3))).max(axis=-1)
        power[0] = 0.0
        floor = np.median(power[1:])
        keep &= power > snr * floor if floor > 0 else power > 0
    elif periods is not None and periods.shape[-3] >= 2:
        P = periods.shape[-3]
        mean = periods.mean(axis=-3, keepdims=True)
        floor = np.sum(np.abs(periods - mean) ** 2, axis=-3) / (P * (P - 1))   # (n_exp, n_bins, n_r)
        power = np.abs(mean[..., 0, :, :]) ** 2
        with np.errstate(divide="ignore", invalid="ignore"):
            stands_out = (power > snr * floor) | ((floor == 0) & (power > 0))
        keep &= np.any(stands_out.reshape(-1, stands_out.shape[-2], stands_out.shape[-1]), axis=(0, 2))
    if band_hz is not None:
        lo, hi = band_hz
        if bin_hz is None or not (np.isfinite(lo) and np.isfinite(hi) and 0 <= lo < hi):
            raise DatasetError(f"band_hz: expected a band (LO, HI) in Hz with 0 <= LO < HI, got {band_hz!r}")
        f = np.arange(keep.size) * bin_hz
        keep &= (f >= lo * (1 - 1e-12)) & (f <= hi * (1 + 1e-12))
    return np.flatnonzero(keep)


#: ``dataset.metadata`` key of the excited-line options (``snr``, ``threshold``, ``band_hz``) that
#: :func:`estimate_frf` takes as its defaults (set by the command line's ``--lines-hz`` and
#: ``--lines-snr``).
LINES_KEY = "excited_lines"


def excited_band_hz(dataset) -> tuple[float, float] | None:
    """The lowest and highest excited line (Hz) of a periodic dataset, by the rule of
    :func:`excited_lines` on the periods after the transient one(s) (as :func:`estimate_frf`);
    None for data that are not periodic or have too few periods."""
    period = int(getattr(dataset, "period", 0) or 0)
    md = dataset.metadata if isinstance(dataset.metadata, dict) else {}
    n_transient = int(md.get("transient_periods", 1))
    if period <= 0 or dataset.n_periods - n_transient < 2:
        return None
    opts = md.get(LINES_KEY, {}) if isinstance(md.get(LINES_KEY, {}), dict) else {}
    R = np.fft.rfft(dataset.periods().r[:, n_transient:], axis=2)
    try:
        k = excited_lines(R.mean(axis=1), float(opts.get("threshold", 1e-8)), periods=R,
                          snr=float(opts.get("snr", EXCITED_SNR)), band_hz=opts.get("band_hz"),
                          bin_hz=dataset.fs / period)
    except DatasetError:
        return None
    k = k[k < period / 2]
    return None if k.size == 0 else (float(k[0] * dataset.fs / period), float(k[-1] * dataset.fs / period))


#: The note of an FRF from realizations (:func:`estimate_frf` on one period per experiment).
REALIZATIONS_NOTE = ("FRF from {n} realizations of one period each: G is their least-squares average and its "
                     "variance comes from the spread across the realizations ({dof} degrees of freedom), which holds "
                     "the noise and the stochastic nonlinear distortion alike (the best linear approximation); no "
                     "period-to-period noise covariance, so no SML refinement")


def _realizations_frf(dataset, threshold, snr, band_hz) -> FRF:
    """The FRF of experiments of one period each: least squares across them, variance from its residual."""
    m, l, n_exp, N = dataset.n_inputs, dataset.n_outputs, dataset.n_experiments, dataset.period
    if n_exp < m + 1:
        raise DatasetError(f"n_experiments: expected at least {m + 1} realizations of one period each (inputs + 1, "
                           f"for a variance from their spread), got {n_exp}")
    opts = dataset.metadata.get(LINES_KEY, {}) if isinstance(dataset.metadata, dict) else {}
    opts = opts if isinstance(opts, dict) else {}
    threshold = float(opts.get("threshold", 1e-8)) if threshold is None else threshold
    snr = float(opts.get("snr", EXCITED_SNR)) if snr is None else snr
    band_hz = (tuple(opts["band_hz"]) if opts.get("band_hz") is not None else None) if band_hz is None else band_hz
    R = np.fft.rfft(dataset.r[:, None], axis=2)                      # (n_exp, 1, bins, n_r)
    k = excited_lines(R[:, 0], threshold, periods=R, snr=snr, band_hz=band_hz, bin_hz=dataset.fs / N)
    k = k[k < N / 2]
    if k.size == 0:
        raise DatasetError("r: no excited line found below the Nyquist frequency")
    U = np.fft.rfft(dataset.u, axis=1)                               # (n_exp, bins, m)
    Y = np.fft.rfft(dataset.y, axis=1)
    Uk, Yk = U[:, k, :].transpose(1, 2, 0), Y[:, k, :].transpose(1, 2, 0)   # (n_k, m, n_exp), (n_k, l, n_exp)
    W = np.linalg.pinv(Uk)
    G = Yk @ W
    dof = n_exp - m
    E = Yk - G @ Uk
    sigma2 = np.sum(np.abs(E) ** 2, axis=2) / dof                   # (n_k, l)
    var = np.einsum("kjb,ka->kab", np.abs(W) ** 2, sigma2)
    inside = np.arange(k.min(), k.max() + 1)
    free = np.setdiff1d(inside, k)
    det, even = free[free % 2 == 1], free[free % 2 == 0]

    def levels(bins):
        level = np.mean(np.abs(Y[:, bins, :]) ** 2, axis=0) if bins.size else np.zeros((0, l))
        return level, np.full_like(level, np.nan)  # no floor without periods

    det_level, det_floor = levels(det)
    even_level, even_floor = levels(even)
    return FRF(
        f_hz=k * dataset.fs / N, G=G, var=var, lines=k, detection_lines=det, detection_level=det_level,
        detection_floor=det_floor, even_lines=even, even_level=even_level, even_floor=even_floor,
        noise_y=sigma2, n_periods=1, n_transient=0, fs=float(dataset.fs), period=N,
        input_names=tuple(dataset.input_names), output_names=tuple(dataset.output_names),
        Y_lines=Yk, U_lines=Uk, notes=(REALIZATIONS_NOTE.format(n=n_exp, dof=dof),),
    )


def _input_snr(Uk: np.ndarray, Cuu: np.ndarray) -> np.ndarray:
    """Smallest singular value of ``Cuu^(-1/2) U`` per line (NaN where ``Cuu`` is singular)."""
    out = np.full(Uk.shape[0], np.nan)
    scale = np.real(np.trace(Cuu, axis1=1, axis2=2)) / Cuu.shape[1]
    ok = scale > 0
    if not np.any(ok):
        return out
    Cn = Cuu[ok] / scale[ok, None, None]
    try:
        L = np.linalg.cholesky(0.5 * (Cn + Cn.conj().transpose(0, 2, 1)))
    except np.linalg.LinAlgError:
        return out
    W = np.linalg.solve(L, Uk[ok]) / np.sqrt(scale[ok])[:, None, None]
    out[ok] = np.linalg.svd(W, compute_uv=False)[:, -1]
    return out


def _check_excitation_rank(Rk: np.ndarray, m: int, f_hz: np.ndarray) -> None:
    """Refuse an excitation whose experiments are dependent at every excited line.

    ``Rk`` is ``(n_exp, n_lines, n_r)``; the MIMO FRF needs ``min(m, n_r)`` independent
    excitation vectors across the experiments at a line (the same ``r`` in every experiment
    gives rank 1 everywhere: no amount of noise-free data then separates the inputs).
    """
    need = min(m, Rk.shape[2], Rk.shape[0])
    if need < 2:
        return
    s = np.linalg.svd(Rk.transpose(1, 2, 0), compute_uv=False)       # (n_lines, min(n_r, n_exp))
    with np.errstate(divide="ignore", invalid="ignore"):
        rel = s[:, need - 1] / s[:, 0]
    dependent = ~(rel > 1e-10)
    if np.all(dependent):
        rank = int(np.max(np.sum(s > 1e-10 * s[:, :1], axis=1)))
        raise DatasetError(
            f"r: expected excitations that are independent across the {Rk.shape[0]} experiments (rank {need} at "
            f"every excited line, e.g. the orthogonal multisines of workbench.excitation), got rank {rank} at "
            f"all {f_hz.size} excited lines ({f_hz[0]:.4g}-{f_hz[-1]:.4g} Hz): every experiment has the same "
            "excitation up to scale"
        )


def estimate_frf(dataset, *, n_transient: int | None = None, threshold: float | None = None,
                 full_covariance: bool = False, snr: float | None = None,
                 band_hz: tuple[float, float] | None = None) -> FRF:
    """Nonparametric FRF of a periodic multi-experiment dataset (see the module docstring).

    Parameters
    ----------
    dataset : Dataset
        Periodic (``period > 0``), ``n_experiments >= n_inputs``.
    n_transient : int, optional
        Leading periods to drop; default ``dataset.metadata["transient_periods"]`` or 1.
    threshold, snr, band_hz : optional
        The excited lines (:func:`excited_lines`): relative amplitude of ``r`` (default 1e-8),
        power over the noise floor of the period mean (default :data:`EXCITED_SNR`) and a band
        in Hz (default: all); each defaults to ``dataset.metadata["excited_lines"]`` when it
        holds it (:data:`LINES_KEY`).
    full_covariance : bool
        Also return the full covariance of ``vec(G)`` per line.

    Returns
    -------
    FRF
    """
    if not getattr(dataset, "period", 0):
        raise DatasetError("period: estimate_frf needs a periodic dataset (period > 0), got period = 0"
                           + _repeat_hint(dataset))
    if n_transient is None:
        n_transient = int(dataset.metadata.get("transient_periods", 1)) if isinstance(dataset.metadata, dict) else 1
    n_transient = integer(n_transient, "n_transient", DatasetError, low=0)
    if dataset.n_periods == 1:
        return _realizations_frf(dataset, threshold, snr, band_hz)
    P = dataset.n_periods - n_transient
    if P < 2:
        raise DatasetError(
            f"n_periods: expected at least {n_transient + 2} periods ({n_transient} transient + 2 for a "
            f"variance), got {dataset.n_periods}"
        )
    m, l, n_exp, N = dataset.n_inputs, dataset.n_outputs, dataset.n_experiments, dataset.period
    if n_exp < m:
        raise DatasetError(
            f"n_experiments: expected at least as many experiments as inputs ({m}) to determine the "
            f"MIMO FRF, got {n_exp}"
        )
    per = dataset.periods()
    R = np.fft.rfft(per.r[:, n_transient:], axis=2)
    opts = dataset.metadata.get(LINES_KEY, {}) if isinstance(dataset.metadata, dict) else {}
    opts = opts if isinstance(opts, dict) else {}
    threshold = float(opts.get("threshold", 1e-8)) if threshold is None else threshold
    snr = float(opts.get("snr", EXCITED_SNR)) if snr is None else snr
    band_hz = (tuple(opts["band_hz"]) if opts.get("band_hz") is not None else None) if band_hz is None else band_hz
    k = excited_lines(R.mean(axis=1), threshold, periods=R, snr=snr, band_hz=band_hz, bin_hz=dataset.fs / N)
    k = k[k < N / 2]  # the Nyquist bin of an even period is real: not usable
    if k.size == 0:
        raise DatasetError("r: no excited line found below the Nyquist frequency")
    _check_excitation_rank(R.mean(axis=1)[:, k, :], m, k * dataset.fs / N)
    U = np.fft.rfft(per.u[:, n_transient:], axis=2)  # (n_exp, P, n_bins, m)
    Y = np.fft.rfft(per.y[:, n_transient:], axis=2)
    Ub, Yb = U.mean(axis=1), Y.mean(axis=1)           # (n_exp, n_bins, .)
    # Per line: U_k (m, n_exp), Y_k (l, n_exp).
    Uk = Ub[:, k, :].transpose(1, 2, 0)
    Yk = Yb[:, k, :].transpose(1, 2, 0)
    s = np.linalg.svd(Uk, compute_uv=False)
    with np.errstate(divide="ignore", over="ignore"):
        cond = s[:, 0] / s[:, -1]
    bad = np.flatnonzero(cond > 1e10)
    if bad.size:
        f_bad = (k[bad] * dataset.fs / N)[:5]
        raise DatasetError(
            f"u: the input spectra of the experiments are (nearly) dependent at {bad.size} excited "
            f"lines (e.g. {np.round(f_bad, 3).tolist()} Hz; condition number up to {cond.max():.3g}); "
            "the MIMO FRF needs an orthogonal multi-experiment excitation"
        )
    W = np.linalg.pinv(Uk)                             # (n_k, n_exp, m)
    G = Yk @ W                                         # (n_k, l, m)
    # Period-to-period residuals e_p = dY_p - G dU_p per experiment.
    dU = (U[:, :, k, :] - Ub[:, None, k, :]).transpose(2, 0, 1, 3)  # (n_k, n_exp, P, m)
    dY = (Y[:, :, k, :] - Yb[:, None, k, :]).transpose(2, 0, 1, 3)  # (n_k, n_exp, P, l)
    E = dY - np.einsum("kab,kjpb->kjpa", G, dU)
    scale = 1.0 / ((P - 1) * P)
    var_e = np.sum(np.abs(E) ** 2, axis=2) * scale                  # (n_k, n_exp, l)
    var = np.einsum("kjb,kja->kab", np.abs(W) ** 2, var_e)
    cov = None
    if full_covariance:
        Ce = np.einsum("kjpa,kjpc->kjac", E, E.conj()) * scale      # (n_k, n_exp, l, l)
        cov = np.einsum("kjb,kjd,kjac->kabcd", W, W.conj(), Ce).reshape(k.size, l * m, l * m)
    noise_y = (np.sum(np.abs(dY) ** 2, axis=2) * scale).mean(axis=1)  # (n_k, l)
    # Joint (y, u) noise covariance of one period, pooled over the experiments (unbiased:
    # the P periods of each experiment give P - 1 degrees of freedom around their mean).
    dZ = np.concatenate([dY, dU], axis=3)                           # (n_k, n_exp, P, l + m)
    noise_dof = n_exp * (P - 1)
    noise_cov = np.einsum("kjpa,kjpc->kac", dZ, dZ.conj()) / noise_dof
    u_snr = _input_snr(Uk, noise_cov[:, l:, l:] / P)

    def levels(bins):
        if bins.size == 0:
            return np.zeros((0, l)), np.zeros((0, l))
        level = np.mean(np.abs(Yb[:, bins, :]) ** 2, axis=0)
        floor = np.mean(np.sum(np.abs(Y[:, :, bins, :] - Yb[:, None, bins, :]) ** 2, axis=1) * scale, axis=0)
        return level, floor

    inside = np.arange(k.min(), k.max() + 1)
    free = np.setdiff1d(inside, k)
    det, even = free[free % 2 == 1], free[free % 2 == 0]
    det_level, det_floor = levels(det)
    even_level, even_floor = levels(even)
    return FRF(
        f_hz=k * dataset.fs / N, G=G, var=var, lines=k, detection_lines=det, detection_level=det_level,
        detection_floor=det_floor, even_lines=even, even_level=even_level, even_floor=even_floor,
        noise_y=noise_y, n_periods=P, n_transient=n_transient, fs=float(dataset.fs), period=N,
        input_names=tuple(dataset.input_names), output_names=tuple(dataset.output_names), cov=cov,
        Y_lines=Yk, U_lines=Uk, noise_cov=noise_cov, noise_dof=noise_dof, u_snr=u_snr,
    )
