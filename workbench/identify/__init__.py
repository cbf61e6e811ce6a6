"""Closed-loop subspace identification by orthogonal decomposition (ORT).

The method of Katayama et al. (the paper's Appendix A) in two steps:

1. **Projection onto the exogenous excitation r.** Everything in the measured ``u`` and ``y``
   that is not a (causal, linear, time-invariant) function of ``r`` is noise, including the
   part of the noise that feedback has correlated with ``u``. Projecting ``u`` and ``y`` onto
   ``r`` keeps their *deterministic components* ``u_d = S_u r`` and ``y_d = G u_d``, which obey
   the open-loop plant relation exactly. Two ways are offered:

   * ``"periodic"`` (exact for periodic excitation): average the steady-state periods and keep
     only the DFT lines at which ``r`` is excited; the result is one exactly periodic period
     per experiment.
   * ``"projection"`` (any exogenous ``r``): least-squares projection of ``u`` and ``y`` onto
     the row space of the block-Hankel matrix of the *past* of ``r`` (a long FIR from ``r`` to
     ``[u, y]``), see :func:`project_onto_excitation`. The window must cover the slowest
     closed-loop poles (0.4 s by default); long windows are solved by conjugate gradients
     whose products are FFT convolutions of twice the window length (the record length
     enters only once, in the correlations), with a block-circulant preconditioner.
   * ``"raw"``: no projection. Chosen automatically for open-loop data (``r`` is the plant
     input itself), where projecting ``u`` onto ``r`` returns ``u`` and a finite FIR window
     could only truncate the plant's memory.

2. **Deterministic subspace step** on the projected data: LQ factorisation of the stacked
   block-Hankel matrix ``[U_f; U_p; Y_p; Y_f]`` (the Cholesky factor of its Gram matrix,
   which is assembled from ``2 i`` lag correlations of the data plus the edge terms, so the
   cost grows with the number of samples, not with samples times rows squared; a QR of the
   formed Hankel matrices when the data are close to noise-free), the oblique projection
   with the N4SID, MOESP or CVA weighting (the paper's Table 2), order from the singular
   values (:func:`select_order`), ``A`` and ``C`` from the shift invariance of the extended
   observability matrix, ``B`` and ``D`` (and, for non-periodic data, one transient state per
   experiment) by linear least squares on the data in the frequency domain, where
   ``Y(z_k) = [C (z_k I - A)^-1 B + D] U(z_k) + C (z_k I - A)^-1 z_k (x(0) - x(N))`` holds
   exactly for a finite record (and without the last term for periodic data). The lines are
   weighted: first by the inverse output rms in a +-5 % band around each line (relative
   errors, so the large low-frequency output of the double integrators does not buy a
   spurious feedthrough that swamps the high-frequency response), then, in a second pass, by
   the inverse rms of the first pass's residual in that band (the noise and model mismatch
   actually left on each line, approximately the best linear unbiased weighting).

For periodic data the block-Hankel matrices are built with wrap-around (circulant) columns of
the averaged period, so there is no transient to handle. Several experiments are stacked by
concatenating their Hankel columns; the Gram matrix is accumulated one experiment at a time,
so no matrix with all columns is ever formed and nothing with ``N`` columns is pseudo-inverted.

The result is a discrete-time :class:`~workbench.models.StateSpaceModel` with ``dt = 1/fs``;
:meth:`StateSpaceModel.d2c` gives the continuous-time model and :func:`modes_from_poles` a mode
summary.
"""

from .._deprecation import callable_package
from ._bd import BD_REWEIGHTING_PASSES
from ._core import (
    PAST_SECONDS,
    RIGID_TOLERANCE_FS_FRACTION,
    RIGID_TOLERANCE_HZ,
    RIGID_TOLERANCE_LINES,
    Identified,
    IdentifySettings,
    Method,
    Weighting,
    identify_open_loop,
    identify_ort,
    load_identified,
    modes_from_poles,
    rigid_tolerance,
)
from ._hankel import N4SID_TRUNCATION, select_order
from ._projection import CG_MAX_ITERATIONS, CG_TOLERANCE, DIRECT_FIR_PARAMETERS, project_onto_excitation
from ._simulation import simulation_vaf

callable_package(__name__, identify_ort, "workbench.identify", "workbench.identify_ort")

__all__ = [
    "Identified",
    "IdentifySettings",
    "identify_ort",
    "identify_open_loop",
    "load_identified",
    "project_onto_excitation",
    "select_order",
    "simulation_vaf",
    "modes_from_poles",
    "rigid_tolerance",
    "Weighting",
    "Method",
    "RIGID_TOLERANCE_HZ",
    "RIGID_TOLERANCE_LINES",
    "RIGID_TOLERANCE_FS_FRACTION",
    "PAST_SECONDS",
    "CG_MAX_ITERATIONS",
    "CG_TOLERANCE",
    "DIRECT_FIR_PARAMETERS",
    "BD_REWEIGHTING_PASSES",
    "N4SID_TRUNCATION",
]
