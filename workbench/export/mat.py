"""The MATLAB / Simulink export: one ``.mat`` file with the controller, the plant and their FRFs.

Variables (``load('k.mat')`` in MATLAB; ``ss(controller.A, controller.B, controller.C,
controller.D, controller.Ts)`` is the controller):

- ``controller``: ``A, B, C, D`` (discrete, the controller convention of
  ``docs/controller.md``: input ``y - r``, feedback sign inside), ``Ts``, ``name``,
  ``input_names``, ``output_names``; ``frf`` ``(n_freq, n_out, n_in)`` on ``f_hz``;
- ``plant``: the design (fitted) model discretized by zero-order hold at ``Ts`` (input delays
  as states): ``A, B, C, D, Ts``, names, ``frf`` on the same grid;
- ``f_hz``: the design grid (:func:`workbench.analysis.frequency_grid`, refined around the
  plant's flexible modes);
- ``mpc`` (MPC only): its prediction model ``A, B`` (``z = [x, w_a]``), the modal model
  ``Ad, Bd, Cm``, the cost ``Q, R, S, P``, the LQR gain ``K``, ``W``, the observer gain ``M``,
  ``horizon``, ``u_max``, ``du_max``, ``y_max`` (``Inf``: no bound).
"""

from __future__ import annotations

import io
import os
from pathlib import Path

import numpy as np
import scipy.io

from ..analysis import flexible_modes_hz, frequency_grid
from ..controllers.mpc import ModalMPC
from ..errors import ControllerError
from ..io import atomic_write
from ..models import LinearController, ModalModel, StateSpaceModel

__all__ = ["export_mat", "mat_variables"]


def _cell(names) -> np.ndarray:
    out = np.empty((1, len(names)), dtype=object)
    for i, s in enumerate(names):
        out[0, i] = str(s)
    return out


def mat_variables(controller: LinearController, plant: ModalModel | StateSpaceModel | None = None) -> dict:
    """The variables of :func:`export_mat` as a dict of dicts and arrays."""
    if not isinstance(controller, LinearController):
        raise ControllerError(f"controller: expected a LinearController, got {type(controller).__name__}")
    K = controller
    fs = 1.0 / K.dt
    if plant is None and isinstance(K, ModalMPC):
        plant = K.design.model
    out: dict = {}
    dense = flexible_modes_hz(plant) if plant is not None else []
    f = frequency_grid(fs, dense=dense)
    out["f_hz"] = f.reshape(-1, 1)
    out["controller"] = dict(A=K.Ak, B=K.Bk, C=K.Ck, D=K.Dk, Ts=K.dt, name=K.name,
                             input_names=_cell(K.input_names), output_names=_cell(K.output_names),
                             frf=K.frequency_response(f))
    if plant is not None:
        ss = plant.to_statespace() if isinstance(plant, ModalModel) else plant
        if not isinstance(ss, StateSpaceModel):
            raise ControllerError(f"plant: expected a ModalModel or StateSpaceModel, got {type(plant).__name__}")
        if ss.is_discrete:
            if not np.isclose(ss.dt, K.dt, rtol=1e-9):
                raise ControllerError(f"plant: expected a continuous model or one at the controller's dt {K.dt}, "
                                      f"got dt = {ss.dt}")
            Pd = ss.delays_as_states() if np.any(ss.input_delay) else ss
        else:
            Pd = ss.c2d(K.dt)
        if Pd.n_inputs != K.n_outputs or Pd.n_outputs != K.n_inputs:
            raise ControllerError(f"plant: expected {K.n_outputs} inputs and {K.n_inputs} outputs (the controller's "
                                  f"channels), got {Pd.n_inputs} and {Pd.n_outputs}")
        out["plant"] = dict(A=Pd.A, B=Pd.B, C=Pd.C, D=Pd.D, Ts=K.dt, input_names=_cell(Pd.input_names),
                            output_names=_cell(Pd.output_names), frf=Pd.frequency_response(f))
    if isinstance(K, ModalMPC):
        d = K.design
        out["mpc"] = dict(A=d.A, B=d.B, Ad=d.Ad, Bd=d.Bd, Cm=d.C, Q=d.Q, R=d.R, S=d.S, P=d.P, K=d.K, W=d.W, M=d.M,
                          horizon=float(K.targets.horizon), u_max=K.u_max, du_max=K.du_max, y_max=K.y_max,
                          Ts=K.dt)
    return out


def export_mat(path: str | os.PathLike, controller: LinearController,
               plant: ModalModel | StateSpaceModel | None = None) -> Path:
    """Write the ``.mat`` file of ``controller`` and ``plant`` (module docstring) atomically.

    Examples
    --------
    >>> import tempfile, pathlib, scipy.io
    >>> from workbench.controllers import baseline_controller
    >>> from workbench.models import paper_model
    >>> K = baseline_controller(paper_model(), 1e4)
    >>> p = export_mat(pathlib.Path(tempfile.mkdtemp()) / "k.mat", K, paper_model())
    >>> v = scipy.io.loadmat(p)
    >>> v["controller"]["A"][0, 0].shape == K.Ak.shape, float(v["plant"]["Ts"][0, 0][0, 0])
    (True, 0.0001)
    """
    variables = mat_variables(controller, plant)
    buf = io.BytesIO()
    scipy.io.savemat(buf, variables, do_compression=True, oned_as="column")
    return atomic_write(path, lambda fh: fh.write(buf.getvalue()))
