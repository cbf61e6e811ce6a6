"""Fitted-model files: a ``workbench.model/1`` file with the modal parameters and their std.

The file holds the continuous-time fitted model's ``A, B, C, D`` (paper block form, see
``docs/model.md``) with the modal parameters and their standard deviations stored beside them
as extras:

``modal_omega``, ``modal_zeta`` (n_modes,), ``modal_b`` (n_modes, m), ``modal_c_q``,
``modal_c_v`` (l, n_modes), ``modal_D`` (l, m), ``modal_input_delay`` (m,), ``modal_kind``
(n_modes,: 0 rigid, 1 flexible, 2 real, 3 viscous), and ``*_std`` for ``omega``, ``zeta``, ``b``, ``c_q``,
``c_v``. Mode names go in the metadata (``modal_mode_names``), the fits' diagnostics in
``fit`` (one entry per fit step, ``FitReport.as_dict``).

:func:`save_model` and :func:`load_model` take any model the pipeline makes (a fit, a modal
model, a state-space model or an identification result) and give back a :class:`ModalModel`
when the file holds the modal parameters, else the :class:`StateSpaceModel`.

Examples
--------
>>> import pathlib, tempfile
>>> from workbench.models import paper_model
>>> path = save_model(pathlib.Path(tempfile.mkdtemp()) / "paper.npz", paper_model())
>>> back = load_model(path)
>>> type(back).__name__, [round(float(f), 1) for f in back.frequency_hz[back.indices("flexible")]]
('ModalModel', [918.4, 1031.5])
"""

from __future__ import annotations

import numpy as np

from .. import modelfile
from ..errors import ModelError
from ..models import ModalModel, StateSpaceModel
from .fitting import FitResult

__all__ = ["save_fitted_model", "load_fitted_model", "modal_std_arrays", "save_model", "load_model"]

_KINDS = ("rigid", "flexible", "real", "viscous")


def modal_std_arrays(result: FitResult) -> dict[str, np.ndarray]:
    """Standard deviations shaped like the model's arrays: omega, zeta, b, c_q, c_v, D."""
    m = result.model
    out = dict(omega=np.zeros(m.n_modes), zeta=np.zeros(m.n_modes), b=np.zeros(m.b.shape),
               c_q=np.zeros(m.c_q.shape), c_v=np.zeros(m.c_v.shape), D=result.std.get("D", np.zeros(m.D.shape)))
    rig = m.integrating()
    if rig.size:
        out["b"][rig] = result.std["rigid.b"]
        out["c_q"][:, rig] = result.std["rigid.c_q"]
        out["c_v"][:, rig] = result.std["rigid.c_v"]
        for j, i in enumerate(rig):
            if m.kinds[i] == "viscous" and "rigid.damping" in result.std:
                out["omega"][i] = result.std["rigid.damping"][j]  # a viscous mode's omega is its damping rate
    for i, nm in enumerate(m.mode_names):
        if i in rig:
            continue
        out["omega"][i] = result.std[f"{nm}.omega"][0]
        out["zeta"][i] = result.std[f"{nm}.zeta"][0]
        out["b"][i] = result.std[f"{nm}.b"]
        out["c_q"][:, i] = result.std[f"{nm}.c_q"]
        out["c_v"][:, i] = result.std[f"{nm}.c_v"]
    return out


def _modal_extras(m: ModalModel) -> dict[str, np.ndarray]:
    return dict(
        modal_omega=m.omega, modal_zeta=m.zeta, modal_b=m.b, modal_c_q=m.c_q, modal_c_v=m.c_v, modal_D=m.D,
        modal_input_delay=np.asarray(m.input_delay, float), modal_kind=np.array([_KINDS.index(k) for k in m.kinds]),
    )


def save_fitted_model(path, result: FitResult, metadata: dict | None = None, *, fs: float | None = None):
    """Write the fitted model (continuous time) with its modal parameters and std (atomic).

    The sample rate of the data it was fitted to (``fs``, default ``1 / dt`` of the fit's
    sampled structure) is stored as ``metadata["fs"]`` (:func:`workbench.modelfile.model_fs`).
    """
    m = result.model
    std = modal_std_arrays(result)
    extras = _modal_extras(m)
    extras.update(modal_omega_std=std["omega"], modal_zeta_std=std["zeta"], modal_b_std=std["b"],
                  modal_c_q_std=std["c_q"], modal_c_v_std=std["c_v"])
    meta = dict(metadata or {})
    meta.update(modal_mode_names=list(m.mode_names), fit=[r.as_dict() for r in result.reports],
                converged=bool(result.converged))
    if fs is None and result.structure.dt > 0:
        fs = 1.0 / result.structure.dt
    return modelfile.save_model(path, m.to_statespace(), extras=extras, metadata=meta, fs=fs)


def save_model(path, model, metadata: dict | None = None, *, fs: float | None = None):
    """Write any model of the pipeline to a ``workbench.model/1`` file (atomic).

    Parameters
    ----------
    path : str or PathLike
        Output file (``.npz``).
    model : FitResult, ModalModel, StateSpaceModel, or a result holding one
        A fit (or anything with a ``result`` that is one, e.g. ``workbench.fit``'s result) is
        written with its standard deviations (:func:`save_fitted_model`); a modal model with
        its modal parameters; a state-space model (or an identification result's ``model``)
        as it is.
    metadata : dict, optional
        JSON-serialisable information stored with it.
    fs : float, optional
        Sample rate (Hz) of the data the model describes, stored as ``metadata["fs"]``
        (default: the fit's rate, or ``1 / dt`` of a discrete model).

    Returns
    -------
    Path
    """
    inner = getattr(model, "result", None)
    if isinstance(inner, FitResult):
        model = inner
    if isinstance(model, FitResult):
        return save_fitted_model(path, model, metadata, fs=fs)
    if isinstance(model, ModalModel):
        meta = dict(metadata or {})
        meta.update(modal_mode_names=list(model.mode_names))
        return modelfile.save_model(path, model.to_statespace(), extras=_modal_extras(model), metadata=meta, fs=fs)
    if not isinstance(model, StateSpaceModel) and isinstance(getattr(model, "model", None), StateSpaceModel):
        model = model.model
    if isinstance(model, StateSpaceModel):
        return modelfile.save_model(path, model, metadata=metadata, fs=fs)
    raise ModelError(f"model: expected a FitResult, ModalModel or StateSpaceModel (or a result holding one), "
                     f"got {type(model).__name__}")


def load_model(path) -> ModalModel | StateSpaceModel:
    """The model in a ``workbench.model/1`` file: the :class:`ModalModel` when the file holds
    the modal parameters (written by :func:`save_model` or ``workbench fit``), else the
    :class:`StateSpaceModel`."""
    model, extras, _ = modelfile.load_model_file(path)
    if "modal_omega" in extras:
        return load_fitted_model(path)
    return model


def load_fitted_model(path) -> ModalModel:
    """The :class:`ModalModel` stored by :func:`save_fitted_model` (from the file's extras)."""
    model, extras, metadata = modelfile.load_model_file(path)
    need = ("modal_omega", "modal_zeta", "modal_b", "modal_c_q", "modal_c_v")
    missing = [k for k in need if k not in extras]
    if missing:
        raise ModelError(f"{path}: expected the fitted modal parameters {list(need)} in the model file's extras, "
                         f"missing {missing} (was it written by 'workbench fit'?)")
    kinds = None
    if "modal_kind" in extras:
        codes = np.asarray(extras["modal_kind"]).astype(int).reshape(-1)
        if np.any((codes < 0) | (codes >= len(_KINDS))):
            raise ModelError(f"modal_kind: expected codes 0 (rigid), 1 (flexible), 2 (real), 3 (viscous), "
                             f"got {codes.tolist()}")
        kinds = [_KINDS[c] for c in codes]
    names = (metadata or {}).get("modal_mode_names")
    return ModalModel(
        np.asarray(extras["modal_omega"]).reshape(-1), np.asarray(extras["modal_zeta"]).reshape(-1),
        extras["modal_b"], extras["modal_c_q"], extras["modal_c_v"], extras.get("modal_D", model.D),
        extras.get("modal_input_delay", model.input_delay), kinds, model.input_names, model.output_names, names,
    )
