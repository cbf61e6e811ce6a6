"""Loop analysis of a discrete controller closed on the (simulated) stage.

The loop follows the controller convention (``docs/controller.md``): the plant is the
zero-order-hold discretization of the stage's linear model at ``fs`` (its input delays
included exactly), the controller ``K(z)`` maps measured ``y`` to plant ``u`` with the
feedback sign inside, and the ``u`` computed at sample ``k`` is applied from ``k + 1``.
With that, the output loop gain, sensitivity and complementary sensitivity are

``L(z) = -G(z) z^-1 K(z)``, ``S = (I + L)^-1``, ``T = I - S``,

and the process sensitivity (disturbance force to position) is ``S G``. They are evaluated
by the closed-loop simulator's module (:func:`workbench.simulate.closed_loop_response`, the
one evaluation of the loop; :func:`loop_response` adds the default frequency grid);
this module turns them into numbers (:func:`loop_metrics`) and searches designs; the targets
and their one check are :mod:`workbench.specification`.
The plant is the simulated stage by default; any model (a fitted or identified model, a
user's own ``workbench.model/1`` file) can take its place.

Flexible band
-------------
The damping check looks at the closed-loop poles near the plant's *own* flexible modes: each
mode ``f_i`` contributes the band ``f_i (1 +/- FLEXIBLE_BAND_MARGIN)`` (20 %), overlapping
bands are merged (:func:`flexible_bands`). The flexible modes are those of a modal model (the
stage's with its effects, e.g. an extra mode), or, for a plain state-space model, its
complex pole pairs above 2 Hz with damping below 0.3 (:func:`flexible_modes_hz`).

Margins
-------
Per loop, with the other loops closed (loop at a time): the loop's own sensitivity is
``S_ii``, so its loop gain is ``l_i = 1 / S_ii - 1``; the gain margin is the smallest
``|20 log10 |l_i||`` where ``l_i`` crosses the negative real axis, the phase margin the
smallest ``180 deg - |arg l_i|`` where ``|l_i| = 1``. The disk margin ``alpha`` (balanced,
skew 0) of loop ``i`` is ``1 / max_f |S_ii - 1/2|`` and the multiloop one (all loops
perturbed at once, conservative) ``1 / max_f sigma_max(S - I/2)``; a disk margin ``alpha``
guarantees the gain range ``[(1 - alpha/2) / (1 + alpha/2), (1 + alpha/2) / (1 - alpha/2)]``
and the phase ``+/- 2 atan(alpha / 2)``.

python-control's ``bandwidth`` only handles SISO continuous systems, so the crossover and
bandwidth searches are done here on a dense frequency grid with log interpolation.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from .errors import ControllerError, WorkbenchError
from .io import jsonable
from .models import LinearController, ModalModel, StateSpaceModel
from .simulate import LoopResponse, closed_loop_matrix, closed_loop_response, plant_model

__all__ = [
    "LoopResponse",
    "LoopMetrics",
    "plant_model",
    "loop_response",
    "closed_loop_matrix",
    "closed_loop_poles",
    "FLEXIBLE_BAND_MARGIN",
    "flexible_modes_hz",
    "flexible_bands",
    "disk_margin_range",
    "pole_damping",
    "loop_metrics",
    "frequency_grid",
    "BandwidthSearch",
    "search_bandwidth",
    "compare_controllers",
    "shifted_plant",
    "gershgorin_ratio",
    "relative_gain_array",
]


# -- frequency domain -------------------------------------------------------------------------
def gershgorin_ratio(L) -> np.ndarray:
    """Per loop and frequency ``sum_{j != i} |L_ij| / |1 + L_ii|``, shape ``(n_freq, l)``.

    The row Gershgorin bands of ``I + L``: where every ratio stays below 1, no band covers the
    origin, so the MIMO loop encircles ``-1`` as the diagonal loops do (the loops may be
    closed and judged one at a time); a ratio near or above 1 near crossover means the axes
    interact there.

    Examples
    --------
    >>> L = np.array([[[1.0, 0.2], [0.0, 3.0]]])            # one frequency
    >>> gershgorin_ratio(L).round(3).tolist()
    [[0.1, 0.0]]
    """
    L = np.asarray(L)
    if L.ndim != 3 or L.shape[1] != L.shape[2]:
        raise ControllerError(f"L: expected a square loop gain of shape (n_freq, l, l), got {L.shape}")
    diag = np.diagonal(L, axis1=1, axis2=2)
    off = np.sum(np.abs(L), axis=2) - np.abs(diag)
    with np.errstate(divide="ignore"):
        return off / np.abs(1.0 + diag)


def relative_gain_array(G) -> np.ndarray:
    """Bristol's relative gain array ``G .* (G^-1)^T`` at every frequency, ``(n_freq, l, l)``
    (complex; a square ``G``). Diagonal entries near 1 mean each input acts on its own output.

    Examples
    --------
    >>> G = np.array([[[2.0, 1.0], [1.0, 2.0]]])
    >>> relative_gain_array(G)[0].real.round(4).tolist()                   # 1 / (1 - 1/4)
    [[1.3333, -0.3333], [-0.3333, 1.3333]]
    """
    G = np.asarray(G)
    if G.ndim != 3 or G.shape[1] != G.shape[2]:
        raise ControllerError(f"G: expected a square response of shape (n_freq, l, l), got {G.shape}")
    return G * np.swapaxes(np.linalg.inv(G), 1, 2)


def frequency_grid(fs: float, f_min: float = 1.0, n: int = 2500, dense: Sequence[float] = ()) -> np.ndarray:
    """Log grid from ``f_min`` to just below Nyquist, refined (+/-8 %) around ``dense`` frequencies."""
    f = [np.geomspace(f_min, 0.499 * fs, n)]
    for fd in dense:
        if 0 < fd < 0.5 * fs:
            f.append(np.linspace(0.92 * fd, min(1.08 * fd, 0.499 * fs), 600))
    return np.unique(np.concatenate(f))


def loop_response(stage_or_model, controller: LinearController, fs: float, f_hz=None) -> LoopResponse:
    """``L``, ``S``, ``T`` and ``S G`` of ``controller`` closed on the discrete plant.

    :func:`workbench.simulate.closed_loop_response` at ``fs`` on ``f_hz`` (default: a dense
    log grid refined around the stage's flexible modes, :func:`frequency_grid`).
    """
    if not fs > 0:
        raise ControllerError(f"fs: expected a sample rate > 0 Hz, got {fs}")
    if f_hz is None:
        f_hz = frequency_grid(fs, dense=_flexible_hz(stage_or_model))
    return closed_loop_response(stage_or_model, controller, f_hz, fs=fs)


# -- time domain (state matrix: workbench.simulate.closed_loop_matrix) ----------------------
def closed_loop_poles(stage_or_model, controller: LinearController, fs: float) -> np.ndarray:
    """Closed-loop z-plane poles (see :func:`closed_loop_matrix`).

    A plant with a feedthrough ``D`` (e.g. an identified model) makes no algebraic loop here:
    the controller's output is applied one sample later, so ``y = C x + D u_a`` with the
    applied input ``u_a`` a state of the loop.
    """
    return np.linalg.eigvals(closed_loop_matrix(stage_or_model, controller, fs))


def pole_damping(z: np.ndarray, fs: float) -> tuple[np.ndarray, np.ndarray]:
    """Natural frequency (Hz) and damping ratio of z-plane poles via ``s = log(z) fs``.

    Poles at ``z = 0`` get frequency ``inf`` and damping 1.
    """
    z = np.asarray(z, complex)
    with np.errstate(divide="ignore"):
        s = np.log(np.where(z == 0, 1e-300, z)) * fs
    wn = np.abs(s)
    zeta = np.where(wn > 0, -s.real / np.where(wn > 0, wn, 1.0), 1.0)
    return wn / (2 * np.pi), zeta


# -- metrics ----------------------------------------------------------------------------------
def _first_crossing(f: np.ndarray, mag: np.ndarray, level: float, falling: bool) -> float:
    """First frequency where ``mag`` crosses ``level`` (downwards if ``falling``); log-interpolated."""
    above = mag > level
    idx = np.nonzero(above[:-1] & ~above[1:])[0] if falling else np.nonzero(~above[:-1] & above[1:])[0]
    if idx.size == 0:
        return float("nan")
    i = idx[0]
    x0, x1 = np.log(f[i]), np.log(f[i + 1])
    y0, y1 = np.log(mag[i]), np.log(mag[i + 1])
    t = (np.log(level) - y0) / (y1 - y0) if y1 != y0 else 0.0
    return float(np.exp(x0 + t * (x1 - x0)))


#: Half-width of the damping band around each flexible mode, relative to its frequency.
FLEXIBLE_BAND_MARGIN = 0.2


def flexible_modes_hz(plant, min_hz: float = 2.0) -> list[float]:
    """Natural frequencies (Hz) of the plant's flexible modes, ascending.

    A stage (its linear modal model with every modal effect, e.g. an extra mode), a
    :class:`~workbench.models.ModalModel` (its ``"flexible"`` modes), or a
    :class:`~workbench.models.StateSpaceModel` (continuous or discrete; its complex pole pairs
    above ``min_hz`` (2 Hz; e.g. an identified model's rigid tolerance) with damping below 0.3).

    Examples
    --------
    >>> from workbench.models import paper_model
    >>> [round(f, 1) for f in flexible_modes_hz(paper_model())]
    [918.4, 1031.5]
    >>> [round(f, 1) for f in flexible_modes_hz(paper_model().to_statespace())]
    [918.4, 1031.5]
    """
    model = None
    if hasattr(plant, "linear_modal"):
        try:
            model = plant.linear_modal()
        except WorkbenchError:  # effects that leave the modal class (e.g. a low-pass)
            model = getattr(plant, "model", None)
    elif hasattr(plant, "model") and isinstance(plant.model, ModalModel):
        model = plant.model
    elif isinstance(plant, ModalModel):
        model = plant
    elif isinstance(plant, StateSpaceModel):
        p = plant.poles()
        if plant.is_discrete:
            p = p[np.abs(p) > 1e-12]
            p = np.log(p) / plant.dt
        p = p[p.imag > 0]
        fn = np.abs(p) / (2 * np.pi)
        zeta = -p.real / np.maximum(np.abs(p), 1e-300)
        keep = (fn > max(float(min_hz), 0.0)) & (zeta < 0.3)
        return sorted(float(f) for f in fn[keep])
    if model is None:
        return []
    return sorted(float(f) for f, k in zip(model.frequency_hz, model.kinds) if k == "flexible")


_flexible_hz = flexible_modes_hz


def flexible_bands(modes_hz, margin: float = FLEXIBLE_BAND_MARGIN) -> tuple[tuple[float, float], ...]:
    """The bands ``f (1 - margin) .. f (1 + margin)`` of the modes ``modes_hz``, merged where they overlap.

    Examples
    --------
    >>> flexible_bands([918.4, 1031.5, 1400.0])
    ((734.72, 1680.0),)
    >>> flexible_bands([100.0, 1000.0], margin=0.1)
    ((90.0, 110.0), (900.0, 1100.0))
    """
    if not (isinstance(margin, (int, float, np.floating)) and 0 <= margin < 1):
        raise ControllerError(f"margin: expected a relative band half-width in [0, 1), got {margin!r}")
    out: list[list[float]] = []
    for f in sorted(float(x) for x in modes_hz):
        lo, hi = f * (1 - margin), f * (1 + margin)
        if out and lo <= out[-1][1]:
            out[-1][1] = max(out[-1][1], hi)
        else:
            out.append([lo, hi])
    return tuple((round(a, 10), round(b, 10)) for a, b in out)


def disk_margin_range(alpha: float) -> tuple[float, float, float]:
    """Gain range ``(low, high)`` (factors) and phase (deg) a balanced disk margin ``alpha`` guarantees.

    Examples
    --------
    >>> [round(v, 3) for v in disk_margin_range(0.5)]
    [0.6, 1.667, 28.072]
    """
    a = float(alpha)
    if not np.isfinite(a) or a <= 0:
        return 1.0, 1.0, 0.0
    if a >= 2:
        return 0.0, float("inf"), 90.0
    return (1 - a / 2) / (1 + a / 2), (1 + a / 2) / (1 - a / 2), float(np.degrees(2 * np.arctan(a / 2)))


def _loop_margins(f: np.ndarray, S: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Per loop (others closed): gain margin (dB), its frequency, phase margin (deg), disk margin."""
    l = S.shape[1]
    gm, gm_f, pm, dm = (np.full(l, np.nan) for _ in range(4))
    for i in range(l):
        s = S[:, i, i]
        with np.errstate(divide="ignore", invalid="ignore"):
            li = 1.0 / s - 1.0
        dm[i] = 1.0 / np.max(np.abs(s - 0.5))
        im = li.imag
        k = np.nonzero((np.sign(im[:-1]) != np.sign(im[1:])) & (np.sign(im[:-1]) != 0))[0]
        best = np.inf
        for j in k:
            t = im[j] / (im[j] - im[j + 1])
            re = li[j].real + t * (li[j + 1].real - li[j].real)
            if re < 0:
                g = -20 * np.log10(-re)
                if abs(g) < abs(best):
                    best, gm_f[i] = g, np.exp(np.log(f[j]) + t * (np.log(f[j + 1]) - np.log(f[j])))
        gm[i] = best if np.isfinite(best) else np.inf
        mag = np.abs(li)
        k = np.nonzero((mag[:-1] - 1) * (mag[1:] - 1) < 0)[0]
        if k.size:
            ph = []
            for j in k:
                t = (1 - mag[j]) / (mag[j + 1] - mag[j])
                a0, a1 = np.angle(li[j]), np.angle(li[j + 1])
                da = np.angle(np.exp(1j * (a1 - a0)))
                ph.append(180.0 - abs(np.degrees(np.angle(np.exp(1j * (a0 + t * da))))))
            pm[i] = min(ph)
        else:
            pm[i] = np.inf
    return gm, gm_f, pm, dm


@dataclass(frozen=True, eq=False)
class LoopMetrics:
    """Numbers that summarise a loop (see :func:`loop_metrics`)."""

    axes: tuple[str, ...]
    crossover_hz: np.ndarray        # first |L_ii| = 1 crossing per axis
    bandwidth_hz: np.ndarray        # first -3 dB crossing of |T_ii| per axis
    sensitivity_bandwidth_hz: float  # first crossing of sigma_max(S) above -3 dB
    S_peak_db: float                # ||S||inf (inverse modulus margin) in dB
    S_peak_hz: float
    spectral_radius: float          # nan for a measured response alone (no poles)
    stable: bool | None             # None: not determined (a measured response without a model)
    flexible_band_hz: tuple[float, float]  # envelope of flexible_bands_hz (nan, nan without modes)
    flexible_poles: np.ndarray      # closed-loop z-poles in the bands (upper half plane)
    flexible_frequency_hz: np.ndarray
    flexible_damping: np.ndarray
    min_flexible_damping: float
    flexible_mode_hz: np.ndarray    # the plant's flexible frequencies
    SG_peak_db: np.ndarray          # peak sigma_max(S G) within +/-5 % of each of them
    flexible_bands_hz: tuple[tuple[float, float], ...] = ()
    gain_margin_db: np.ndarray = None       # per loop, others closed (inf: no phase crossover)
    gain_margin_hz: np.ndarray = None
    phase_margin_deg: np.ndarray = None     # per loop, others closed (inf: no unity crossing)
    disk_margin: np.ndarray = None          # per loop, balanced disk margin alpha
    disk_margin_mimo: float = float("nan")  # all loops at once (conservative, sigma_max)

    def to_dict(self) -> dict:
        """JSON-ready summary (the ``workbench validate --json`` keys; NaN and infinity are ``None``)."""
        fl = jsonable

        return {
            "crossover_hz": {a: fl(v) for a, v in zip(self.axes, self.crossover_hz)},
            "bandwidth_hz": {a: fl(v) for a, v in zip(self.axes, self.bandwidth_hz)},
            "sensitivity_bandwidth_hz": fl(self.sensitivity_bandwidth_hz),
            "S_peak_db": fl(self.S_peak_db),
            "S_peak_hz": fl(self.S_peak_hz),
            "stable": None if self.stable is None else bool(self.stable),
            "spectral_radius": fl(self.spectral_radius),
            "flexible_damping": fl(self.min_flexible_damping),
            "flexible_poles": [{"frequency_hz": float(f), "damping": float(d)}
                               for f, d in zip(self.flexible_frequency_hz, self.flexible_damping)],
            "SG_peak_db": {f"{f:.1f}": fl(v) for f, v in zip(self.flexible_mode_hz, self.SG_peak_db)},
            "flexible_bands_hz": [list(b) for b in self.flexible_bands_hz],
            "gain_margin_db": _per_axis(self.axes, self.gain_margin_db),
            "phase_margin_deg": _per_axis(self.axes, self.phase_margin_deg),
            "disk_margin": _per_axis(self.axes, self.disk_margin),
            "disk_margin_mimo": fl(self.disk_margin_mimo),
        }


def _per_axis(axes, values) -> dict:
    if values is None:
        return {}
    return {a: jsonable(v) for a, v in zip(axes, values)}


def loop_metrics(stage_or_model, controller: LinearController, fs: float, *,
                 flexible_band_hz: tuple[float, float] | None = None, band_margin: float = FLEXIBLE_BAND_MARGIN,
                 f_hz=None, response: LoopResponse | None = None, modes_hz=None) -> LoopMetrics:
    """Close ``controller`` on the plant at ``fs`` and summarise the loop.

    Parameters
    ----------
    stage_or_model : Stage, ModalModel, StateSpaceModel or None
        The plant (continuous; discretized by ZOH at ``fs`` with its input delays). None with
        a measured ``response`` (:func:`workbench.simulate.measured_loop_response`): the
        frequency-domain numbers only, no poles (``stable`` None, no flexible damping).
    controller : LinearController
        Discrete controller at ``dt = 1/fs`` (feedback sign inside).
    fs : float
        Sample rate in Hz.
    flexible_band_hz : (float, float), optional
        One band whose closed-loop poles (observer poles included) must be damped; default
        the plant's own flexible modes, each ``+/- band_margin`` (:func:`flexible_bands`).
    band_margin : float
        Relative half-width of each mode's band (default :data:`FLEXIBLE_BAND_MARGIN`).
    modes_hz : sequence of float, optional
        The plant's flexible frequencies (default :func:`flexible_modes_hz`).
    f_hz : array_like, optional
        Frequency grid; default a dense log grid refined around the stage's flexible modes.

    Returns
    -------
    LoopMetrics
    """
    if stage_or_model is None and response is None:
        raise ControllerError("response: expected a measured loop response when no plant model is given")
    resp = response or loop_response(stage_or_model, controller, fs, f_hz)
    f = resp.f_hz
    l = resp.L.shape[1]
    Ld = np.abs(np.diagonal(resp.L, axis1=1, axis2=2))
    Td = np.abs(np.diagonal(resp.T, axis1=1, axis2=2))
    xo = np.array([_first_crossing(f, Ld[:, i], 1.0, True) for i in range(l)])
    bw = np.array([_first_crossing(f, Td[:, i], 10 ** (-3 / 20), True) for i in range(l)])
    sS = resp.sigma_S[:, 0]
    s_bw = _first_crossing(f, sS, 10 ** (-3 / 20), False)
    i_pk = int(np.argmax(sS))
    if stage_or_model is None:   # a measured response alone: no poles
        z, rho = np.zeros(0, complex), float("nan")
    else:
        z = closed_loop_poles(stage_or_model, controller, fs)
        rho = float(np.max(np.abs(z))) if z.size else 0.0
    fn, zeta = pole_damping(z, fs)
    if modes_hz is None:
        modes_hz = () if stage_or_model is None else flexible_modes_hz(stage_or_model)
    modes = np.array(sorted(modes_hz), float)
    if flexible_band_hz is not None:
        lo, hi = (float(v) for v in flexible_band_hz)
        if not 0 <= lo < hi:
            raise ControllerError(f"flexible_band_hz: expected (low, high) in Hz with 0 <= low < high, "
                                  f"got {flexible_band_hz}")
        bands = ((lo, hi),)
    else:
        bands = flexible_bands(modes, band_margin)
    inband = np.zeros(z.shape, bool)
    for b_lo, b_hi in bands:
        inband |= (fn >= b_lo) & (fn <= b_hi)
    sel = inband & (z.imag >= 0)
    order = np.argsort(fn[sel])
    fz, dz = fn[sel][order], zeta[sel][order]
    lo, hi = (bands[0][0], bands[-1][1]) if bands else (float("nan"), float("nan"))
    gm, gm_f, pm, dm = _loop_margins(f, resp.S)
    half = resp.S - 0.5 * np.eye(l)[None]
    dm_mimo = 1.0 / float(np.max(np.linalg.svd(half, compute_uv=False)[:, 0]))
    sg = np.linalg.svd(resp.SG, compute_uv=False)[:, 0]
    pk = []
    for fm in modes:
        w = (f >= 0.95 * fm) & (f <= 1.05 * fm)
        pk.append(20 * np.log10(sg[w].max()) if np.any(w) else np.nan)
    return LoopMetrics(
        axes=tuple(resp.output_names) or tuple(f"y{i + 1}" for i in range(l)),
        crossover_hz=xo, bandwidth_hz=bw, sensitivity_bandwidth_hz=s_bw,
        S_peak_db=float(20 * np.log10(sS[i_pk])), S_peak_hz=float(f[i_pk]),
        spectral_radius=rho, stable=None if stage_or_model is None else bool(rho < 1.0),
        flexible_band_hz=(float(lo), float(hi)),
        flexible_poles=z[sel][order], flexible_frequency_hz=fz, flexible_damping=dz,
        min_flexible_damping=float(dz.min()) if dz.size else float("nan"),
        flexible_mode_hz=modes, SG_peak_db=np.array(pk, float), flexible_bands_hz=bands,
        gain_margin_db=gm, gain_margin_hz=gm_f, phase_margin_deg=pm, disk_margin=dm, disk_margin_mimo=dm_mimo,
    )


@dataclass(frozen=True, eq=False)
class BandwidthSearch:
    """Result of :func:`search_bandwidth`: the highest passing parameter and its loop."""

    parameter: float
    metrics: LoopMetrics
    tried: tuple[tuple[float, float, bool], ...]   # (parameter, S_peak_db, stable)

    @property
    def crossover_hz(self) -> float:
        """The lowest per-axis crossover of the passing design."""
        return float(np.nanmin(self.metrics.crossover_hz))


def search_bandwidth(make, stage_or_model, fs: float, *, s_max_db: float = 6.0, lo: float = 10.0,
                     hi: float = 400.0, step: float = 10.0, tol: float = 0.5, f_hz=None,
                     growth: float | None = None) -> BandwidthSearch:
    """Highest bandwidth parameter whose loop is stable with ``||S||inf <= s_max_db``.

    Scans ``make(bandwidth) -> LinearController`` upwards from ``lo`` in ``step`` (or by the
    factor ``growth`` when given) until the first failure or ``hi``, then bisects between the
    last pass and that failure down to ``tol``. The plant can be the stage or a model (a
    design searching on its own design model). Raises :class:`ControllerError` if ``lo``
    already fails.
    """
    if f_hz is None:
        f_hz = frequency_grid(fs, n=1500, dense=_flexible_hz(stage_or_model))
    tried = []

    def ok(bw: float):
        m = loop_metrics(stage_or_model, make(bw), fs, f_hz=f_hz)
        good = bool(m.stable and m.S_peak_db <= s_max_db)
        tried.append((float(bw), float(m.S_peak_db), bool(m.stable)))
        return good, m

    good, best = ok(lo)
    if not good:
        raise ControllerError(f"lo: expected a passing design at {lo:g}, got ||S||inf = {best.S_peak_db:.2f} dB "
                              f"(stable: {best.stable})")
    a, b = lo, None
    x = lo * growth if growth else lo + step
    while x <= hi:
        g, m = ok(x)
        if not g:
            b = x
            break
        a, best = x, m
        x = x * growth if growth else x + step
    if b is not None:
        while b - a > tol:
            mid = 0.5 * (a + b)
            g, m = ok(mid)
            if g:
                a, best = mid, m
            else:
                b = mid
    return BandwidthSearch(float(a), best, tuple(tried))


def compare_controllers(stage_or_model, controllers: dict, fs: float, *, scan_model=None, rng=0):
    """Loop response, metrics and closed-loop poles of several controllers on one plant.

    Returns ``(designs, scans)``: ``designs[name] = (controller, LoopResponse, LoopMetrics,
    z-poles)`` and, when ``scan_model`` (the feedforward's design model) is given and the
    plant is a stage, ``scans[name] = ScanResult`` for every stable loop: the inputs of
    :func:`workbench.plots.control.add_control_section`.
    """
    designs, scans = {}, {}
    for name, K in controllers.items():
        resp = loop_response(stage_or_model, K, fs)
        m = loop_metrics(stage_or_model, K, fs, response=resp)
        designs[name] = (K, resp, m, closed_loop_poles(stage_or_model, K, fs))
        if scan_model is not None and m.stable and hasattr(stage_or_model, "simulator"):
            from .servo import simulate_scan

            scans[name] = simulate_scan(stage_or_model, K, scan_model, rng=rng)
    return designs, scans


def shifted_plant(plant, scale: float):
    """``plant`` with every flexible frequency scaled by ``scale`` (a stage through
    :class:`~workbench.effects.ModeShift`, a modal model directly); ``None`` for a plain
    state-space model (its modes are not separable)."""
    from .effects import ModeShift

    if hasattr(plant, "with_effects") and hasattr(plant, "model"):
        return plant.with_effects(*ModeShift.every(plant.model, scale))
    if isinstance(plant, ModalModel):
        for shift in ModeShift.every(plant, scale):
            plant = shift.apply_modal(plant)
        return plant
    return None
