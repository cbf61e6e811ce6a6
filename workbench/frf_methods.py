"""One entry to the nonparametric FRF estimates, with the method chosen from the data.

:func:`estimate_frf_auto` runs one of

* ``"periodic"`` -- periodic averaging (:func:`workbench.frf.estimate_frf`): an exactly
  periodic ``r``, at least two steady-state periods, enough experiments for its noise
  covariance (``n_exp (P - 1) >= l + 2``, what the SML fit needs);
* ``"lpm"`` -- the local polynomial method (:func:`workbench.frf_lpm.lpm_frf`): a non-periodic
  record (filtered noise, a point-to-point setpoint, a measured shaker voltage), or a periodic
  one with too few periods after its transient; in closed loop this is the three-point
  estimate ``G_yr G_ur^-1``;
* ``"robust-bla"`` -- the robust best linear approximation (:func:`workbench.frf_bla.robust_bla`):
  a periodic ``r`` in several realizations (``n_exp`` a multiple ``M >= 2`` of ``m`` whose
  realizations differ), separating the noise and the nonlinear distortion variances;

and says in ``FRF.notes`` which and why (the first note).
"""

from __future__ import annotations

import dataclasses
from typing import Literal

import numpy as np

from .errors import DatasetError
from .frf import FRF, estimate_frf
from .frf_bla import robust_bla
from .frf_lpm import lpm_frf
from .periodicity import is_periodic

__all__ = ["FRFMethod", "FRF_METHODS", "choose_frf_method", "estimate_frf_auto", "is_periodic"]

FRFMethod = Literal["auto", "periodic", "lpm", "robust-bla"]
FRF_METHODS = ("auto", "periodic", "lpm", "robust-bla")


def _realizations_differ(r: np.ndarray, m: int) -> bool:
    """Several blocks of ``m`` experiments whose excitations are not copies of the first block's."""
    n_exp = r.shape[0]
    if n_exp < 2 * m or n_exp % m:
        return False
    first = r[:m]
    scale = max(np.max(np.abs(r)), 1e-300)
    return all(np.max(np.abs(r[i * m:(i + 1) * m] - first)) > 1e-6 * scale for i in range(1, n_exp // m))


def choose_frf_method(dataset, *, for_fit: bool = False) -> tuple[str, str]:
    """The method :func:`estimate_frf_auto` uses on ``dataset`` and why (a sentence).

    ``for_fit=True``: the choice for :func:`workbench.fit.fit_dataset`, whose sample
    maximum-likelihood refinement uses the period means and their spread itself: ``"periodic"``
    whenever periodic averaging gives an FRF (``r`` repeats exactly, two steady-state periods),
    otherwise the same choice.
    """
    m, l, n_exp = dataset.n_inputs, dataset.n_outputs, dataset.n_experiments
    if not dataset.period:
        return "lpm", "method lpm: the record is not periodic (period = 0)"
    if dataset.n_periods == 1 and _realizations_differ(dataset.r, m):
        return "robust-bla", (f"method robust-bla: {n_exp // m} realizations of {m} experiment(s) with different "
                              "excitations, one period each")
    if not is_periodic(dataset.r, dataset.period):
        return "lpm", (f"method lpm: r does not repeat exactly with the period {dataset.period} (a measured "
                       "excitation); the record is treated as non-periodic")
    n_tr = min(int(dataset.metadata.get("transient_periods", 1)), dataset.n_periods - 1)
    P = dataset.n_periods - n_tr
    if for_fit and P >= 2:
        return "periodic", f"method periodic: {P} steady-state periods of {n_exp} experiment(s), for the fit"
    if _realizations_differ(dataset.r, m) and P >= 1:
        return "robust-bla", (f"method robust-bla: {n_exp // m} realizations of {m} experiment(s) with different "
                              f"excitations, {P} period(s) each after {n_tr} transient")
    if P >= 2 and n_exp * (P - 1) >= l + 2:
        return "periodic", f"method periodic: {P} steady-state periods of {n_exp} experiment(s)"
    return "lpm", (f"method lpm: {dataset.n_periods} period(s) with {n_tr} transient leave n_exp (P - 1) = "
                   f"{n_exp * max(P - 1, 0)} noise degrees of freedom for periodic averaging (at least l + 2 = "
                   f"{l + 2} needed); the transient is estimated instead, from the non-excited lines")


def estimate_frf_auto(dataset, method: FRFMethod = "auto", **options) -> FRF:
    """The FRF of ``dataset`` by ``method`` (default: chosen from the data, see the module docstring).

    Parameters
    ----------
    dataset : Dataset
    method : {"auto", "periodic", "lpm", "robust-bla"}
    **options
        Passed to the estimator (e.g. ``degree`` and ``dof`` of the LPM).

    Returns
    -------
    FRF
        ``notes[0]`` says which method and why.
    """
    if method not in FRF_METHODS:
        raise DatasetError(f"method: expected one of {list(FRF_METHODS)}, got {method!r}")
    if method == "auto":
        method, why = choose_frf_method(dataset)
    else:
        why = f"method {method}: as requested"
    if method == "lpm" and dataset.period and not is_periodic(dataset.r, dataset.period):
        dataset = dataset.replace(period=0)
    estimator = {"periodic": estimate_frf, "lpm": lpm_frf, "robust-bla": robust_bla}[method]
    frf = estimator(dataset, **options)
    return dataclasses.replace(frf, notes=(why,) + tuple(frf.notes))
