"""The paper's modal model as a CasADi expression graph over named, scaled parameters.

A :class:`ModalStructure` is built from a :class:`~workbench.models.ModalModel` (the starting
point, usually the modal conversion of a subspace estimate) plus :class:`StructureOptions`.
It owns

* the parameter vector ``p`` (free entries only, scaled so every entry is O(1) at the start),
  its bounds and labels;
* a CasADi function ``G(p, w)`` giving the response at one angular frequency, lifted over a
  grid with ``map``;
* the way back, ``to_modal(p)`` -> :class:`ModalModel`.

Scaling: natural frequencies and damping ratios are fitted as ``log(w / w0)`` and
``log(zeta / zeta0)``; mode vectors as multiples of their starting rms. The flexible
``b_i`` / ``c_i`` scale ambiguity (only their product is identifiable) is removed by fixing the
largest-magnitude entry of each ``c_qi`` at its starting value. Rigid modes share the dynamics
``1/s^2``, so only ``C_r B_r`` is identifiable: either the output columns are fixed (unit vectors,
eq. (20)) and ``B_r`` is fitted, or ``C_r`` is fitted with ``B_r`` fixed. A rigid mode with
viscous damping (kind ``"viscous"``, ``1 / (s (s + c))``) belongs to the same group, with its
damping ``c`` (the rate of its real pole, rad/s) fitted and its stiffness held at zero.

Sampled data: when ``dt > 0`` the response is the **exact zero-order-hold equivalent** of the
modal model, evaluated per 2x2 mode block in closed form (``Phi = exp(A_i dt)``,
``Gamma = int_0^dt exp(A_i s) ds [0; 1]``) and ``c (zI - Phi)^-1 Gamma b``. This is chosen over
"correcting" the measured FRF back to continuous time because the ZOH equivalent of a
double integrator or a resonance is not the continuous response times a fixed factor (the
rigid modes' ``T^2 (z + 1) / (2 (z - 1)^2)`` has a zero at ``z = -1``, resonances alias), so
any correction of the data would be approximate; the closed form is exact (tested to 1e-8
against :meth:`StateSpaceModel.c2d`) and costs a few operations per mode and line. An input
delay ``tau = (d + delta) dt`` is exact too: the held input switches inside the sample, giving
``(zI - Phi)^-1 (Gamma(dt - delta dt) + Phi(dt - delta dt) Gamma(delta dt) z^-1) z^-d``.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from typing import Literal

import casadi as ca
import numpy as np

from .._checks import as_real_array
from ..errors import ConfigError, FitError
from ..models import ModalModel

__all__ = ["StructureOptions", "ParameterBlock", "ModalStructure"]

_TAYLOR_ORDER = 16


#: Bounds of the damping ratio of a fitted mode, by kind: an underdamped (flexible) pair and a
#: pair of real poles (an overdamped "real" mode).
ZETA_BOUNDS = {"flexible": (1e-5, 0.999), "real": (1.0001, 1e3)}
#: A start at or beyond a damping bound starts this factor inside it (1 %, in the log scale of
#: the parameter), so the fit that follows one ended at its bound can move.
ZETA_INSIDE = 1.01


@dataclass(frozen=True, kw_only=True)
class StructureOptions:
    """What the modal structure fits.

    Parameters
    ----------
    rigid_outputs : {"unit", "fixed", "free"}
        ``"unit"``: rigid output columns are the unit vectors of eq. (20) (needs as many rigid
        modes as outputs) and zero velocity columns, the rigid ``b`` rows are fitted (start:
        ``C_q,r B_r`` of the starting model, which keeps its low-frequency response);
        ``"fixed"``: the starting model's rigid columns are kept; ``"free"``: the rigid output
        columns are fitted and the rigid ``b`` rows are kept.
    parasitic : bool or tuple of str
        Fit a parasitic stiffness ``w_p^2`` and damping ``2 zeta_p w_p`` (both >= 0, start 0
        unless the starting model has them) on every rigid mode (``True``) or on the named ones.
    max_parasitic_hz : float
        Upper bound of a parasitic frequency (the sampled form uses a Taylor series valid there).
    fit_feedthrough : bool
        Fit the feedthrough ``D``.
    fit_delay : bool
        Fit one input delay common to all inputs (start: mean of the model's ``input_delay``).
        With ``dt > 0`` it is bounded to the sample interval that holds the start.
    frequency_range : float
        Natural frequencies may move by this relative amount from the start (log bounds).
    """

    rigid_outputs: Literal["unit", "fixed", "free"] = "unit"
    parasitic: bool | tuple[str, ...] = False
    max_parasitic_hz: float = 50.0
    fit_feedthrough: bool = False
    fit_delay: bool = False
    frequency_range: float = 0.3

    def __post_init__(self) -> None:
        if self.rigid_outputs not in ("unit", "fixed", "free"):
            raise ConfigError(f"rigid_outputs: expected 'unit', 'fixed' or 'free', got {self.rigid_outputs!r}")
        if not 0 < self.frequency_range < 1:
            raise ConfigError(f"frequency_range: expected a value in (0, 1), got {self.frequency_range}")
        if not self.max_parasitic_hz > 0:
            raise ConfigError(f"max_parasitic_hz: expected > 0 Hz, got {self.max_parasitic_hz}")


@dataclass(frozen=True, eq=False)
class ParameterBlock:
    """One named physical parameter array and how it maps to the scaled vector.

    ``log``: ``value = start * exp(p)``; ``linear``: ``value = scale * p``. Only entries with
    ``free`` set are decision variables; the others stay at ``start``.
    """

    name: str
    start: np.ndarray
    transform: Literal["log", "linear"]
    scale: np.ndarray
    free: np.ndarray
    lower: np.ndarray
    upper: np.ndarray

    @property
    def n_free(self) -> int:
        return int(np.count_nonzero(self.free))

    def p_start(self) -> np.ndarray:
        if self.transform == "log":
            return np.zeros(self.n_free)
        flat = (self.start / self.scale).reshape(-1, order="F")
        return flat[self.free.reshape(-1, order="F")]

    def free_indices(self) -> list[tuple[int, ...]]:
        """Array indices of the free entries, in parameter-vector (column-major) order."""
        flat = np.nonzero(self.free.reshape(-1, order="F"))[0]
        return [tuple(int(i) for i in np.unravel_index(k, self.start.shape, order="F")) for k in flat]

    def expression(self, p_block):
        """Physical value (SX, shape of ``start`` flattened column-major) from free entries."""
        start = self.start.reshape(-1, order="F")
        free = self.free.reshape(-1, order="F")
        scale = np.broadcast_to(self.scale, self.start.shape).reshape(-1, order="F")
        out = [None] * start.size
        j = 0
        for k in range(start.size):
            if free[k]:
                v = p_block[j]
                out[k] = start[k] * ca.exp(v) if self.transform == "log" else scale[k] * v
                j += 1
            else:
                out[k] = ca.SX(start[k])
        return ca.vertcat(*out) if out else ca.SX(0, 1)


def _rms(x) -> float:
    x = np.asarray(x, float)
    v = float(np.sqrt(np.mean(x**2))) if x.size else 0.0
    return v if v > 0 else 1.0


def _block(name, start, transform, scale, free=None, lower=-np.inf, upper=np.inf) -> ParameterBlock:
    start = np.asarray(start, float)
    free = np.ones(start.shape, bool) if free is None else np.broadcast_to(free, start.shape).copy()
    scale = np.broadcast_to(np.asarray(scale, float), start.shape).copy()
    n = int(np.count_nonzero(free))
    lo = np.broadcast_to(np.asarray(lower, float), (n,)).copy()
    hi = np.broadcast_to(np.asarray(upper, float), (n,)).copy()
    return ParameterBlock(name, start, transform, scale, free, lo, hi)


# -- closed-form per-mode sampled dynamics ---------------------------------------------------
def _mode_phi_gamma(kind: str, a, c, t):
    """Entries of ``Phi = exp(A t)`` and ``Gamma = int_0^t exp(A s) ds [0; 1]`` for the block
    ``A = [[0, 1], [-a, -c]]`` (``a = w^2``, ``c = 2 zeta w``). ``kind``: "rigid" (a = c = 0),
    "flexible" (underdamped), "real" (overdamped), "taylor" (small a, c: augmented series)."""
    if kind == "rigid":
        return 1.0, t, 0.0, 1.0, t * t / 2, t
    if kind == "taylor":
        M = ca.SX.zeros(3, 3)
        M[0, 1] = t
        M[1, 0] = -a * t
        M[1, 1] = -c * t
        M[1, 2] = t
        E = ca.SX.eye(3)
        term = ca.SX.eye(3)
        for k in range(1, _TAYLOR_ORDER + 1):
            term = ca.mtimes(term, M) / k
            E = E + term
        return E[0, 0], E[0, 1], E[1, 0], E[1, 1], E[0, 2], E[1, 2]
    sig = c / 2
    disc = a - sig * sig
    wd = ca.sqrt(ca.fabs(disc))
    if kind == "flexible":
        C, S = ca.cos(wd * t), ca.sin(wd * t) / wd
    else:
        C, S = ca.cosh(wd * t), ca.sinh(wd * t) / wd
    e = ca.exp(-sig * t)
    p11, p12, p21, p22 = e * (C + sig * S), e * S, -a * e * S, e * (C - sig * S)
    g1 = (1 - p22 - c * p12) / a
    return p11, p12, p21, p22, g1, p12


def _cmul(a, b):
    return (a[0] * b[0] - a[1] * b[1], a[0] * b[1] + a[1] * b[0])


def _cdiv(a, b):
    den = b[0] * b[0] + b[1] * b[1]
    return ((a[0] * b[0] + a[1] * b[1]) / den, (a[1] * b[0] - a[0] * b[1]) / den)


@dataclass(frozen=True, eq=False)
class ModalStructure:
    """Symbolic modal model over scaled parameters (see the module docstring).

    Build with :meth:`from_model`. ``dt`` is the sample time of the data it is compared with
    (``0``: continuous-time response).

    Examples
    --------
    >>> from workbench.models import paper_model
    >>> st = ModalStructure.from_model(paper_model(), dt=1e-4)
    >>> G = st.frequency_response(st.p0, [10.0, 918.4])
    >>> G.shape
    (2, 6, 6)
    """

    start: ModalModel
    options: StructureOptions
    dt: float
    blocks: tuple[ParameterBlock, ...]
    delay_samples: int

    # -- construction ----------------------------------------------------------------------
    @classmethod
    def from_model(cls, model: ModalModel, options: StructureOptions | None = None, *,
                   dt: float = 0.0) -> ModalStructure:
        """The structure of ``model`` with ``options``; ``model`` is the starting point."""
        if not isinstance(model, ModalModel):
            raise ConfigError(f"model: expected a ModalModel, got {type(model).__name__}")
        opts = options or StructureOptions()
        if not isinstance(opts, StructureOptions):
            raise ConfigError(f"options: expected StructureOptions, got {type(opts).__name__}")
        dt = float(dt)
        if not np.isfinite(dt) or dt < 0:
            raise ConfigError(f"dt: expected 0 (continuous) or a sample time > 0 s, got {dt}")
        l, _m = model.n_outputs, model.n_inputs
        rig = model.integrating()
        viscous = np.array([model.kinds[i] == "viscous" for i in rig], bool)
        blocks: list[ParameterBlock] = []
        # rigid modes ------------------------------------------------------------------
        if rig.size:
            b_r, cq_r, cv_r = model.b[rig], model.c_q[:, rig], model.c_v[:, rig]
            if opts.rigid_outputs == "unit":
                if rig.size != l:
                    raise ConfigError(
                        f"rigid_outputs: 'unit' needs as many rigid modes as outputs ({l}), the model has "
                        f"{rig.size}; use 'fixed' or 'free'")
                b_r = cq_r @ b_r  # same low-frequency response with unit output columns
                cq_r, cv_r = np.eye(l), np.zeros((l, l))
            row_scale = np.array([_rms(r) for r in b_r])[:, None]
            fit_b = opts.rigid_outputs != "free"
            blocks.append(_block("rigid.b", b_r, "linear", row_scale, free=fit_b))
            cq_scale = _rms(cq_r)
            blocks.append(_block("rigid.c_q", cq_r, "linear", cq_scale, free=not fit_b))
            cv_free = np.zeros(cv_r.shape, bool) if fit_b else np.ones(cv_r.shape, bool)
            blocks.append(_block("rigid.c_v", cv_r, "linear", cq_scale * 1e-3, free=cv_free))
            names = [model.mode_names[i] for i in rig]
            if opts.parasitic is True:
                par = ~viscous
            elif opts.parasitic is False:
                par = np.zeros(rig.size, bool)
            else:
                plain = [n for n, v in zip(names, viscous) if not v]
                unknown = set(opts.parasitic) - set(plain)
                if unknown:
                    raise ConfigError(f"parasitic: unknown rigid modes {sorted(unknown)}; rigid modes (without "
                                      f"viscous damping) are {plain}")
                par = np.array([n in opts.parasitic for n in names])
            w_max = 2 * np.pi * opts.max_parasitic_hz
            k_all, c_all = model.block_coefficients()
            k0 = np.where(par, k_all[rig], 0.0)
            c0 = np.where(par | viscous, c_all[rig], 0.0)
            if np.any(k0 > w_max**2) or np.any(c0 > 2 * w_max):
                raise ConfigError(f"parasitic: start frequencies above max_parasitic_hz={opts.max_parasitic_hz}")
            if np.any((~par) & (~viscous) & (model.omega[rig] > 0)):
                raise ConfigError("model: rigid modes with omega > 0 need parasitic=True for those modes")
            k_scale = (2 * np.pi) ** 2
            c_scale = np.where(viscous & (c0 > 0), c0, 2 * np.pi * 0.1)
            blocks.append(_block("rigid.stiffness", k0, "linear", k_scale, free=par, lower=0.0,
                                 upper=w_max**2 / k_scale))
            c_free = par | viscous
            blocks.append(_block("rigid.damping", c0, "linear", c_scale, free=c_free, lower=0.0,
                                 upper=2 * w_max / c_scale[c_free]))
        # flexible and real modes ------------------------------------------------------------
        for i in range(model.n_modes):
            kind = model.kinds[i]
            if i in rig:
                continue
            name = model.mode_names[i]
            w0, z0 = float(model.omega[i]), float(model.zeta[i])
            if not (w0 > 0 and z0 > 0):
                raise ConfigError(f"model: mode {name} needs omega > 0 and zeta > 0, got {w0}, {z0}")
            lr = np.log1p(opts.frequency_range)
            blocks.append(_block(f"{name}.omega", [w0], "log", 1.0, lower=-lr, upper=lr))
            z_lo, z_hi = ZETA_BOUNDS["flexible" if kind == "flexible" else "real"]
            # a start at or beyond a bound (e.g. a previous fit that ended there) is moved inside it
            z0 = min(max(z0, z_lo * ZETA_INSIDE), z_hi / ZETA_INSIDE)
            zlo, zhi = np.log(z_lo / z0), np.log(z_hi / z0)
            blocks.append(_block(f"{name}.zeta", [z0], "log", 1.0, lower=zlo, upper=zhi))
            blocks.append(_block(f"{name}.b", model.b[i], "linear", _rms(model.b[i])))
            cq = model.c_q[:, i]
            free = np.ones(l, bool)
            free[int(np.argmax(np.abs(cq)))] = False  # removes the b/c scale ambiguity
            blocks.append(_block(f"{name}.c_q", cq, "linear", _rms(cq), free=free))
            blocks.append(_block(f"{name}.c_v", model.c_v[:, i], "linear", _rms(cq) / w0))
        # feedthrough and delay ----------------------------------------------------------
        d_scale = 1.0
        flex = [i for i in range(model.n_modes) if i not in rig]
        if flex:
            d_scale = 1e-2 * max(_rms(np.outer(model.c_q[:, i], model.b[i])) / model.omega[i] ** 2 for i in flex)
        blocks.append(_block("D", model.D, "linear", d_scale, free=opts.fit_feedthrough))
        if np.ptp(model.input_delay) > 0:
            raise ConfigError(f"model: input delays must be equal for all inputs, got {model.input_delay.tolist()}")
        tau0 = float(np.mean(model.input_delay))
        d = int(np.floor(tau0 / dt + 1e-9)) if dt > 0 else 0
        if opts.fit_delay and dt > 0:
            blocks.append(_block("delay", [tau0], "linear", dt, lower=d, upper=d + 1))
        elif opts.fit_delay:
            blocks.append(_block("delay", [tau0], "linear", 1e-4, lower=0.0, upper=1e3))
        else:
            blocks.append(_block("delay", [tau0], "linear", 1.0, free=False))
        return cls(model, opts, dt, tuple(blocks), d)

    # -- parameter bookkeeping ----------------------------------------------------------------
    def _block(self, name: str) -> ParameterBlock | None:
        for b in self.blocks:
            if b.name == name:
                return b
        return None

    @property
    def n_params(self) -> int:
        return sum(b.n_free for b in self.blocks)

    @property
    def p0(self) -> np.ndarray:
        """Scaled start vector."""
        return np.concatenate([b.p_start() for b in self.blocks]) if self.blocks else np.zeros(0)

    @property
    def lower(self) -> np.ndarray:
        return np.concatenate([b.lower for b in self.blocks])

    @property
    def upper(self) -> np.ndarray:
        return np.concatenate([b.upper for b in self.blocks])

    @property
    def labels(self) -> tuple[str, ...]:
        """One label per free parameter, e.g. ``m1.omega`` or ``rigid.b[2,5]`` (0-based)."""
        out = []
        for b in self.blocks:
            for idx in b.free_indices():
                out.append(b.name if b.start.size == 1 else f"{b.name}[{','.join(map(str, idx))}]")
        return tuple(out)

    def _symbolic_physical(self, p) -> dict:
        vals, j = {}, 0
        for b in self.blocks:
            e = b.expression(p[j:j + b.n_free])
            j += b.n_free
            vals[b.name] = ca.reshape(e, *b.start.shape) if b.start.ndim == 2 else e
        return vals

    def physical_function(self) -> ca.Function:
        """CasADi function ``p -> all physical entries`` (blocks concatenated, column-major)."""
        p = ca.SX.sym("p", self.n_params)
        vals = self._symbolic_physical(p)
        return ca.Function("physical", [p], [ca.vertcat(*[ca.vec(vals[b.name]) for b in self.blocks])])

    def physical(self, p) -> dict[str, np.ndarray]:
        """Physical parameter arrays (by block name) at the scaled vector ``p``."""
        p = self._check_p(p)
        flat = np.array(self.physical_function()(p)).reshape(-1)
        return self.split_physical(flat)

    def split_physical(self, flat) -> dict[str, np.ndarray]:
        """Split a concatenated physical vector (as from :meth:`physical_function`) per block."""
        out, j = {}, 0
        for b in self.blocks:
            n = b.start.size
            out[b.name] = np.asarray(flat[j:j + n], float).reshape(b.start.shape, order="F")
            j += n
        return out

    def _check_p(self, p) -> np.ndarray:
        p = as_real_array(p, "p", 1, FitError)
        if p.shape != (self.n_params,):
            raise FitError(f"p: expected {self.n_params} parameters, got {p.shape}")
        return p

    def to_modal(self, p) -> ModalModel:
        """The :class:`ModalModel` at the scaled vector ``p`` (continuous time)."""
        v = self.physical(p)
        return self.modal_from_physical(v)

    def modal_from_physical(self, v: dict[str, np.ndarray]) -> ModalModel:
        model = self.start
        omega, zeta = model.omega.copy(), model.zeta.copy()
        b, c_q, c_v = model.b.copy(), model.c_q.copy(), model.c_v.copy()
        rig = model.integrating()
        if rig.size:
            b[rig], c_q[:, rig], c_v[:, rig] = v["rigid.b"], v["rigid.c_q"], v["rigid.c_v"]
            k, c = v["rigid.stiffness"], v["rigid.damping"]
            viscous = np.array([model.kinds[i] == "viscous" for i in rig], bool)
            w = np.where(k > 0, np.sqrt(np.maximum(k, 0)), np.where(c > 0, 1e-12, 0.0))
            omega[rig] = np.where(viscous, c, w)
            zeta[rig] = np.where(viscous, 0.0, np.where(w > 0, c / (2 * np.where(w > 0, w, 1.0)), 0.0))
        for i in range(model.n_modes):
            if i in rig:
                continue
            nm = model.mode_names[i]
            omega[i], zeta[i] = v[f"{nm}.omega"][0], v[f"{nm}.zeta"][0]
            b[i], c_q[:, i], c_v[:, i] = v[f"{nm}.b"], v[f"{nm}.c_q"], v[f"{nm}.c_v"]
        tau = v["delay"][0]
        return dataclasses.replace(model, omega=omega, zeta=zeta, b=b, c_q=c_q, c_v=c_v, D=v["D"],
                                   input_delay=float(tau))

    # -- responses -----------------------------------------------------------------------------
    def response_expression(self, p, w):
        """Real and imaginary parts ``(l, m)`` of the response at angular frequency ``w``."""
        model = self.start
        l, m = model.n_outputs, model.n_inputs
        v = self._symbolic_physical(p)
        tau = v["delay"][0]
        fit_delay = self._block("delay").n_free > 0
        Gr, Gi = ca.SX.zeros(l, m), ca.SX.zeros(l, m)
        rig = model.integrating()
        par = self._block("rigid.damping").free if rig.size else np.zeros(0, bool)
        terms = []  # (kind, a, c, cq (l,), cv (l,), brow (1, m)) per mode, or a rigid group
        if rig.size:
            B, Cq, Cv = v["rigid.b"], v["rigid.c_q"], v["rigid.c_v"]
            plain = np.nonzero(~par)[0]
            if plain.size:  # shared 1/s^2 dynamics: one scalar response for the group
                idx = [int(i) for i in plain]
                terms.append(("rigid", 0.0, 0.0, ca.mtimes(Cq[:, idx], B[idx, :]), ca.mtimes(Cv[:, idx], B[idx, :])))
            for r in np.nonzero(par)[0]:
                r = int(r)
                kind = "taylor" if self.dt > 0 else "flexible_ct"
                terms.append((kind, v["rigid.stiffness"][r], v["rigid.damping"][r],
                              ca.mtimes(Cq[:, r], B[r, :]), ca.mtimes(Cv[:, r], B[r, :])))
        for i in range(model.n_modes):
            if i in rig:
                continue
            nm = model.mode_names[i]
            wi, zi = v[f"{nm}.omega"], v[f"{nm}.zeta"]
            brow = ca.reshape(v[f"{nm}.b"], 1, m)
            terms.append((model.kinds[i], wi * wi, 2 * zi * wi, ca.mtimes(v[f"{nm}.c_q"], brow),
                          ca.mtimes(v[f"{nm}.c_v"], brow)))
        if self.dt > 0:
            T = self.dt
            z = (ca.cos(w * T), ca.sin(w * T))
            d = self.delay_samples
            delta = tau / T - d if fit_delay else float(self._block("delay").start[0] / T - d)
            t0, t1 = T - delta * T, delta * T
            zd = (ca.cos(w * T * d), -ca.sin(w * T * d))  # z^-d
            zinv = (z[0], -z[1])
            for kind, a, c, Mq, Mv in terms:
                kd = "flexible" if kind == "flexible_ct" else kind
                p11, p12, p21, p22, g1, g2 = _mode_phi_gamma(kd, a, c, T)
                if fit_delay or delta != 0.0:
                    q11, q12, q21, q22, h1, h2 = _mode_phi_gamma(kd, a, c, t0)
                    _, _, _, _, e1, e2 = _mode_phi_gamma(kd, a, c, t1)
                    # Gamma0 + Gamma1 z^-1 with Gamma0 = Gamma(t0), Gamma1 = Phi(t0) Gamma(t1)
                    G1 = (q11 * e1 + q12 * e2, q21 * e1 + q22 * e2)
                    gv1 = (h1 + G1[0] * zinv[0], G1[0] * zinv[1])
                    gv2 = (h2 + G1[1] * zinv[0], G1[1] * zinv[1])
                else:
                    gv1, gv2 = (g1, 0.0), (g2, 0.0)
                zm11 = (z[0] - p11, z[1])
                zm22 = (z[0] - p22, z[1])
                det = _cmul(zm11, zm22)
                det = (det[0] - p12 * p21, det[1])
                n1 = _cmul(zm22, gv1)
                n1 = (n1[0] + p12 * gv2[0], n1[1] + p12 * gv2[1])
                n2 = _cmul(zm11, gv2)
                n2 = (n2[0] + p21 * gv1[0], n2[1] + p21 * gv1[1])
                h_q = _cmul(_cdiv(n1, det), zd)
                h_v = _cmul(_cdiv(n2, det), zd)
                Gr += Mq * h_q[0] + Mv * h_v[0]
                Gi += Mq * h_q[1] + Mv * h_v[1]
            Dd = v["D"]
            Gr += Dd * zd[0]
            Gi += Dd * zd[1]
        else:
            s = (0.0, w)
            ed = (ca.cos(w * tau), -ca.sin(w * tau))
            for _kind, a, c, Mq, Mv in terms:
                den = (a - w * w, c * w)
                hq = _cmul(_cdiv((1.0, 0.0), den), ed)
                hv = _cmul(_cdiv(s, den), ed)
                Gr += Mq * hq[0] + Mv * hv[0]
                Gi += Mq * hq[1] + Mv * hv[1]
            Gr += v["D"] * ed[0]
            Gi += v["D"] * ed[1]
        return Gr, Gi

    def response_function(self) -> ca.Function:
        """``G(p, w) -> [vec(Re G); vec(Im G)]`` (``2 l m`` values) at one angular frequency."""
        p = ca.SX.sym("p", self.n_params)
        w = ca.SX.sym("w")
        Gr, Gi = self.response_expression(p, w)
        return ca.Function("G", [p, w], [ca.vertcat(ca.vec(Gr), ca.vec(Gi))])

    def frequency_response(self, p, f_hz) -> np.ndarray:
        """Numeric response at ``f_hz`` (Hz), shape ``(n_freq, l, m)``, exact ZOH if ``dt > 0``."""
        p = self._check_p(p)
        f = as_real_array(f_hz, "f_hz", (0, 1), FitError).reshape(-1)
        l, m = self.start.n_outputs, self.start.n_inputs
        F = self.response_function().map(f.size)
        out = np.array(F(p, (2 * np.pi * f)[None, :]))  # (2lm, n_freq)
        re = out[: l * m].T.reshape(f.size, m, l).transpose(0, 2, 1)
        im = out[l * m:].T.reshape(f.size, m, l).transpose(0, 2, 1)
        return re + 1j * im
