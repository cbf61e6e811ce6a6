"""Export of designed controllers to the real-time target: C99 sources and MATLAB files.

Layer above the controllers (it reads them through their public API: ``Ak .. Dk``, ``dt``,
the names, the controller file's metadata, and for the MPC its design). See ``docs/export.md``.

- :func:`export_c`: ``PREFIX.c`` and ``PREFIX.h`` (C99, no allocation, libm only) for a linear
  controller in its deployment form (:mod:`~workbench.export.realization`,
  :mod:`~workbench.export.c_linear`) or a bounded modal MPC with its embedded dual active-set
  QP solver (:mod:`~workbench.export.c_mpc`);
- :func:`~workbench.export.mat.export_mat`: the ``.mat`` file of the controller and plant;
- :func:`~workbench.export.build.run_exported`: compile with the system compiler and run on a
  recorded sequence (the cross-checks and the benchmark).
"""

from __future__ import annotations

import os
from pathlib import Path

from ..controllers.mpc import ModalMPC
from ..errors import ControllerError
from ..io import atomic_write_text
from ..models import LinearController
from .realization import Realization, deployment_realization

__all__ = ["export_c", "Realization", "deployment_realization"]


def _info(K: LinearController, metadata: dict | None) -> dict:
    md = metadata or {}
    info = {"name": K.name, "sample rate": f"{1.0 / K.dt:g} Hz (dt = {K.dt!r} s)",
            "inputs (measured, y - r)": list(K.input_names), "outputs (plant inputs)": list(K.output_names)}
    for key in ("script", "model", "targets", "specification"):
        if md.get(key):
            info[key] = md[key]
    return info


def export_c(controller: LinearController, directory: str | os.PathLike, *, prefix: str = "controller",
             metadata: dict | None = None, u_max=None, antiwindup_hz: float = 100.0,
             output_transform=None) -> tuple[Path, Path]:
    """Write ``DIR/PREFIX.h`` and ``DIR/PREFIX.c`` for ``controller``; returns their paths.

    Parameters
    ----------
    controller : LinearController
        A linear controller (baseline, pole placement, a user's), or a
        :class:`~workbench.controllers.mpc.ModalMPC` (bounded: the constrained law with its QP;
        unbounded: its linear equivalent).
    directory : path
    prefix : str
        C identifier prefix of every exported function and macro.
    metadata : dict, optional
        The controller file's metadata: ``rigid_gain`` (the input transformation is its
        inverse), ``specification``, ``targets``, ``script``, ``model`` (written in the header).
    u_max : float or array_like, optional
        Linear controllers: saturation per input (default none). The MPC uses its own bounds.
    antiwindup_hz : float
        Linear controllers: back-calculation pole of the integrators while saturated.
    output_transform : array_like, optional
        The sensor transformation stage (default the identity).

    Examples
    --------
    >>> import tempfile
    >>> from workbench.controllers import baseline_controller
    >>> from workbench.models import paper_model
    >>> h, c = export_c(baseline_controller(paper_model(), 1e4), tempfile.mkdtemp(), prefix="bl")
    >>> h.name, "int bl_step(const double y[BL_N_IN], double u[BL_N_OUT]);" in h.read_text()
    ('bl.h', True)
    """
    from .c_linear import c_identifier, linear_c_sources

    if not isinstance(controller, LinearController):
        raise ControllerError(f"controller: expected a LinearController, got {type(controller).__name__}")
    p = c_identifier(prefix)
    md = metadata or {}
    info = _info(controller, md)
    if isinstance(controller, ModalMPC) and controller.bounded:
        from .c_mpc import mpc_c_sources

        header, source = mpc_c_sources(controller, p, info, output_transform=output_transform)
    else:
        r = deployment_realization(controller, rigid_gain=md.get("rigid_gain"), u_max=u_max,
                                   antiwindup_hz=antiwindup_hz, output_transform=output_transform)
        info["realization"] = (f"{r.n_x} core states in {len(r.blocks)} blocks (sizes "
                               f"{[k for _, k in r.blocks]}), {r.n_s} delay states, "
                               f"{sum(r.integrator)} integrators with anti-windup at {antiwindup_hz:g} Hz")
        header, source = linear_c_sources(r, p, info)
    d = Path(directory)
    d.mkdir(parents=True, exist_ok=True)
    return atomic_write_text(d / f"{p}.h", header), atomic_write_text(d / f"{p}.c", source)
