"""The measured lines a gap analysis compares models on, with the consistent noise model.

:class:`GapLines` holds, at the excited lines of a periodic dataset, the period means
``Y_k``, ``U_k`` and the joint noise covariance ``C_Z,k`` of :class:`workbench.frf.FRF`, and
evaluates any model response ``G_k`` on them with the sample maximum-likelihood (SML) cost of
:mod:`workbench.fit.sml`:

.. math::

    V(G) = \\sum_k \\operatorname{tr}(E_k^H C_{e,k}^{-1} E_k), \\quad E_k = Y_k - G_k U_k, \\quad
    C_{e,k} = [I, -G_k] C_{Z,k} [I, -G_k]^H / P .

For the right model ``V`` has mean ``(nu / q) n_lines n_exp l`` (``nu`` the noise degrees of
freedom, ``q = nu - l``), so ``V`` over that mean, the *normalised residual*, is about 1; a
model that misses an effect has it well above 1 on the lines the effect touches.
"""

from __future__ import annotations

import numpy as np

from ..errors import DatasetError
from ..fit.sml import cost_moments, normalised_elements, parameter_covariance_factor, scaled_chi2_sf, whitened
from ..frf import U_SNR_MIN, relative_error

__all__ = ["GapLines", "relative_rms", "record_noise", "realization_noise"]


class GapLines:
    """The excited lines of an FRF with period means and noise covariance (see the module).

    Parameters
    ----------
    frf : FRF
        From :func:`workbench.frf.estimate_frf` on periodic data with at least two periods
        (``Y_lines``, ``U_lines``, ``noise_cov``).
    band_hz : (float, float), optional
        Lines used (default: every excited line above 0 Hz).
    """

    def __init__(self, frf, band_hz=None) -> None:
        if frf.Y_lines is None or frf.noise_cov is None or not frf.noise_dof:
            raise DatasetError("data: expected periodic data with at least two steady-state periods (the gap "
                               "analysis needs the period-to-period noise covariance), got an FRF without it")
        f = np.asarray(frf.f_hz, float)
        keep = f > 0
        if band_hz is not None:
            keep &= (f >= band_hz[0]) & (f <= band_hz[1])
        if not np.any(keep):
            raise DatasetError(f"band_hz: expected a band holding excited lines, got {band_hz}")
        self.frf = frf
        self.f_hz = f[keep]
        self.Y = np.asarray(frf.Y_lines)[keep]
        self.U = np.asarray(frf.U_lines)[keep]
        self.Cz = np.asarray(frf.noise_cov)[keep]
        self.G_hat = np.asarray(frf.G)[keep]
        self.u_snr = None if frf.u_snr is None else np.asarray(frf.u_snr)[keep]
        self.P = int(frf.n_periods)
        self.nu = int(frf.noise_dof)
        self.fs = float(frf.fs)
        self.l, self.m, self.n_exp = self.Y.shape[1], self.U.shape[1], self.Y.shape[2]
        if self.nu - self.l < 2:
            raise DatasetError(f"data: expected more noise degrees of freedom than outputs + 1 (n_exp (P - 1) = "
                               f"{self.nu}, l = {self.l}); record more periods")
        self.n_lines = self.f_hz.size
        self.n_real = 2 * self.l * self.n_exp * self.n_lines
        self.input_names = tuple(frf.input_names)
        self.output_names = tuple(frf.output_names)
        self.noise = "spread"
        self.R = None
        self.E_next = None
        self._keep = keep
        self._Linv: np.ndarray | None = None         # the whitening when it does not depend on G

    def with_reference(self, dataset) -> GapLines:
        """A copy holding the period means of the excitation ``r`` at the lines, ``R``
        ``(n_lines, n_r, n_exp)`` (noise-free regressors for the final check)."""
        per = dataset.periods()
        Rf = np.fft.rfft(np.asarray(per.r[:, self.frf.n_transient:], float), axis=2).mean(axis=1)  # (n_exp, bins, r)
        out = object.__new__(GapLines)
        out.__dict__.update(self.__dict__)
        out.R = Rf[:, np.asarray(self.frf.lines)[self._keep], :].transpose(1, 2, 0)
        return out

    def with_record_noise(self, Ce: np.ndarray, nu: int, E_next: np.ndarray | None = None) -> GapLines:
        """A copy whose residual covariance at every line is ``Ce`` ``(n_lines, l, l)`` (that of
        the period means, estimated with ``nu`` degrees of freedom), whatever the model."""
        out = object.__new__(GapLines)
        out.__dict__.update(self.__dict__)
        Cz = np.zeros_like(self.Cz)
        Cz[:, :self.l, :self.l] = self.P * np.asarray(Ce)
        out.Cz = Cz
        out.nu = int(nu)
        out.noise = "record"
        out.E_next = E_next
        # C_e is the same for every model: its inverse Cholesky factor once, not at every evaluation
        Ce = 0.5 * (np.asarray(Ce) + np.conj(np.swapaxes(np.asarray(Ce), 1, 2)))
        try:
            out._Linv = np.linalg.inv(np.linalg.cholesky(Ce))
        except np.linalg.LinAlgError:
            out._Linv = None
        return out

    def _whitened(self, G: np.ndarray) -> np.ndarray:
        if self._Linv is not None:
            return self._Linv @ (self.Y - G @ self.U)
        return whitened(G, self.Y, self.U, self.Cz, self.P)

    # -- the cost ---------------------------------------------------------------------------------
    def residual(self, G: np.ndarray) -> np.ndarray:
        """Whitened real residual (unit variance entries for the right model), ``(n_real,)``."""
        r = self._whitened(G)
        return np.sqrt(2.0) * np.concatenate([r.real.reshape(-1), r.imag.reshape(-1)])

    def cost(self, G: np.ndarray) -> float:
        """The SML cost ``V(G)``."""
        r = self.residual(G)
        return 0.5 * float(r @ r)

    def line_cost(self, G: np.ndarray) -> np.ndarray:
        """Per line ``tr(E^H C_e^-1 E)``, shape ``(n_lines,)`` (mean ``(nu / q) l n_exp`` each)."""
        r = self._whitened(G)
        return np.sum(np.abs(r) ** 2, axis=(1, 2))

    def output_cost(self, G: np.ndarray) -> np.ndarray:
        """Per line and output ``|G_hat - G|^2 / var(G_hat)`` summed over inputs, ``(n_lines, l)``
        (the variance at the model, as :meth:`workbench.fit.sml.SMLProblem.normalised_residuals`)."""
        return normalised_elements(G, self.G_hat, self.U, self.Cz, self.P).sum(axis=2)

    @property
    def line_mean(self) -> float:
        """Expected :meth:`line_cost` of one line for the right model."""
        return self.nu / (self.nu - self.l) * self.l * self.n_exp

    @property
    def lr_scale(self) -> float:
        """``q / nu``: turns ``2 (V0 - V1)`` into a statistic that is about chi-square (the noise
        covariance is estimated with ``nu`` degrees of freedom; see :mod:`workbench.fit.sml`)."""
        return (self.nu - self.l) / self.nu

    def normalised(self, G: np.ndarray, n_params: int = 0) -> float:
        """``V(G)`` over its expectation for a right model with ``n_params`` fitted parameters."""
        mean, _ = cost_moments(self.nu, self.l, self.n_exp, self.n_lines, n_params)
        return self.cost(G) / mean

    def normalised_from_cost(self, cost: float, n_params: int = 0) -> float:
        """A cost over its expectation for a right model with ``n_params`` fitted parameters."""
        mean, _ = cost_moments(self.nu, self.l, self.n_exp, self.n_lines, n_params)
        return float(cost) / mean

    def consistency(self, G: np.ndarray, n_params: int = 0) -> float:
        """p-value of ``V(G)`` against its distribution for a right model (scaled chi-square)."""
        mean, var = cost_moments(self.nu, self.l, self.n_exp, self.n_lines, n_params)
        return scaled_chi2_sf(self.cost(G), mean, var)

    @property
    def covariance_factor(self) -> float:
        """Small-sample factor of the parameter covariance ``(J^T J)^-1`` (see :mod:`workbench.fit.sml`)."""
        return parameter_covariance_factor(self.nu, self.l)

    # -- measured FRF error -----------------------------------------------------------------------
    def snr_ok(self, threshold: float = U_SNR_MIN) -> np.ndarray:
        """Lines where ``u``'s SNR makes ``G_hat = Y U^-1`` the plant's (all if unknown)."""
        if self.u_snr is None:
            return np.ones(self.n_lines, bool)
        return np.nan_to_num(self.u_snr, nan=0.0) >= threshold

    def frf_error(self, G: np.ndarray, band_hz=(1.0, 3000.0)) -> float:
        """Rms over the lines of ``||G - G_hat||_F / ||G_hat||_F``, on the lines in ``band_hz``
        where ``u``'s SNR is at least :data:`workbench.frf.U_SNR_MIN` (NaN when none)."""
        sel = self.snr_ok() & (self.f_hz >= band_hz[0]) & (self.f_hz <= band_hz[1])
        return relative_rms(G[sel], self.G_hat[sel])


def relative_rms(G: np.ndarray, G_ref: np.ndarray) -> float:
    """Rms over lines of ``||G - G_ref||_F / ||G_ref||_F`` (NaN for no lines)."""
    if G.shape[0] == 0:
        return float("nan")
    e = relative_error(G, G_ref)
    return float(np.sqrt(np.mean(e**2)))


def record_noise(dataset, lines: GapLines, G_at, *, n_bins: int = 12,
                 n_transient: int | None = None) -> tuple[np.ndarray, int, np.ndarray]:
    """The covariance of the period means' residual at every line, from the record itself.

    The steady periods are taken as one record of ``P N`` samples; its DFT divided by ``P`` is
    the period mean at the excited bins ``k P`` and, at the bins between them, noise and leakage
    of the same covariance as the mean's error (the leakage of the record is smooth in
    frequency, and present at the excited bins alike). There ``E = Y - G U`` (``G_at(f)`` the
    model's response; no excitation there, so a model error enters only through ``u``'s noise)
    holds the noise alone; its outer products over the experiments and the ``n_bins`` such bins
    nearest a line are that line's covariance (``n_exp n_bins`` degrees of freedom).

    Parameters
    ----------
    dataset : Dataset
        The periodic record the FRF of ``lines`` was estimated from.
    lines : GapLines
    G_at : callable
        ``G_at(f_hz) -> (n_f, l, m)`` model response.
    n_bins : int
        Bins pooled per line.
    n_transient : int, optional
        Transient periods dropped (default: those of the FRF).

    Returns
    -------
    Ce : ndarray, shape (n_lines, l, l)
    nu : int
        The complex samples pooled into a line's covariance.
    E_next : ndarray, shape (n_lines, P - 1, l, n_exp)
        The residual on the bins ``k P + i`` next to each line: noise alone (null draws).
    """
    n_tr = lines.frf.n_transient if n_transient is None else int(n_transient)
    per = dataset.periods()
    y = np.asarray(per.y[:, n_tr:], float)
    u = np.asarray(per.u[:, n_tr:], float)
    n_exp, P, N = y.shape[:3]
    if P < 2:
        raise DatasetError(f"data: expected at least two steady periods for the record's noise, got {P}")
    Yf = np.fft.rfft(y.reshape(n_exp, P * N, -1), axis=1) / P
    Uf = np.fft.rfft(u.reshape(n_exp, P * N, -1), axis=1) / P
    kl = np.rint(lines.f_hz * N / lines.fs).astype(int)             # line bins (of one period)
    lo, hi = int(kl.min()) * P, int(kl.max()) * P
    bins = np.arange(max(lo - P // 2, 1), min(hi + P // 2 + 1, P * N // 2))
    bins = bins[bins % P != 0]
    E = Yf[:, bins].transpose(1, 2, 0) - G_at(bins * lines.fs / (P * N)) @ Uf[:, bins].transpose(1, 2, 0)
    outer = np.einsum("bae,bce->bac", E, E.conj())                    # (n_bins, l, l)
    cum = np.concatenate([np.zeros((1, lines.l, lines.l), complex), np.cumsum(outer, axis=0)])
    centre = kl * P
    n_near = min(int(n_bins), bins.size)
    i0 = np.clip(np.searchsorted(bins, centre) - n_near // 2, 0, bins.size - n_near)
    i1 = i0 + n_near
    cs = (i1 - i0) * n_exp
    if n_near * n_exp < 2 * lines.l + 2:
        raise DatasetError("data: too few bins between the excited lines for the record's noise")
    Ce = (cum[i1] - cum[i0]) / cs[:, None, None]
    # the noise alone next to each line (bins k P + i, i = 1 .. P - 1): null draws for the final check
    nb = np.clip(centre[:, None] + np.arange(1, P)[None, :], 1, P * N // 2 - 1)      # (n_lines, P - 1)
    fb = nb * lines.fs / (P * N)
    Gb = G_at(fb.reshape(-1)).reshape(nb.shape + (lines.l, lines.m))
    Yb = Yf[:, nb].transpose(1, 2, 3, 0)                              # (n_lines, P - 1, l, n_exp)
    Ub = Uf[:, nb].transpose(1, 2, 3, 0)
    E_next = Yb - Gb @ Ub
    Ce = 0.5 * (Ce + np.conj(np.swapaxes(Ce, 1, 2)))
    return Ce, int(cs.min()), E_next


def realization_noise(lines: GapLines, *, n_lines: int = 7) -> tuple[np.ndarray, int]:
    """The covariance of one experiment's residual at every line from the spread over realizations.

    With more experiments than inputs (``M`` phase realizations of the multisine, ``m``
    experiments each), the residual of each experiment's period means about the measured FRF,
    ``E = Y - G_hat U``, holds the noise *and* the stochastic nonlinear distortion of its
    realization (which the period-to-period spread does not see: it repeats every period); its
    outer products pooled over the ``n_lines`` lines nearest a line, with ``n_exp - m`` degrees
    of freedom per line, are that line's covariance: the total variance a fit of the best linear
    approximation is to be weighted by (Pintelon & Schoukens, ch. 4).

    Returns
    -------
    Ce : ndarray, shape (n_lines, l, l)
    nu : int
        The degrees of freedom of a line's covariance.
    """
    dof = lines.n_exp - lines.m
    if dof < 1:
        raise DatasetError(f"data: expected more experiments than inputs for the realization spread (several "
                           f"phase realizations), got {lines.n_exp} experiments for {lines.m} inputs")
    E = lines.Y - lines.G_hat @ lines.U                              # (n_lines, l, n_exp)
    outer = np.einsum("kae,kce->kac", E, E.conj())
    cum = np.concatenate([np.zeros((1, lines.l, lines.l), complex), np.cumsum(outer, axis=0)])
    n = min(int(n_lines), lines.n_lines)
    i0 = np.clip(np.arange(lines.n_lines) - n // 2, 0, lines.n_lines - n)
    Ce = (cum[i0 + n] - cum[i0]) / (n * dof)
    Ce = 0.5 * (Ce + np.conj(np.swapaxes(Ce, 1, 2)))
    return Ce, int(n * dof)
