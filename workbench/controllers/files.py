"""Controller files: ``workbench.controller/1`` (NPZ), see ``docs/controller.md``.

Arrays ``Ak, Bk, Ck, Dk`` (float), ``dt`` (scalar, s), ``input_names`` / ``output_names``
(string arrays), ``name`` and ``schema`` (scalar strings); optionally ``metadata`` (a JSON
string) and a controller's own arrays beside them (``file_arrays()``, e.g. the ``mpc_*``
arrays of :class:`~workbench.controllers.mpc.ModalMPC`, read by
:func:`~workbench.controllers.mpc.load_mpc`). Files are written atomically by the package's one NPZ container
(:func:`workbench.io.save_npz` / :func:`workbench.io.load_npz`).
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np

from ..errors import ControllerError, WorkbenchError
from ..io import load_npz, save_npz
from .base import LinearController

__all__ = ["SCHEMA", "save_controller", "load_controller", "load_controller_file"]

SCHEMA = "workbench.controller/1"
_ARRAYS = ("Ak", "Bk", "Ck", "Dk")


def save_controller(path: str | os.PathLike, controller: LinearController, metadata: dict | None = None) -> Path:
    """Write ``controller`` to ``path`` (``.npz``) atomically; returns the path.

    Examples
    --------
    >>> import tempfile, pathlib
    >>> from workbench.controllers import baseline_controller
    >>> from workbench.models import paper_model
    >>> K = baseline_controller(paper_model(), 1e4)
    >>> p = pathlib.Path(tempfile.mkdtemp()) / "k.npz"
    >>> _ = save_controller(p, K)
    >>> bool(np.allclose(load_controller(p).Ak, K.Ak))
    True
    """
    if not isinstance(controller, LinearController):
        raise ControllerError(f"controller: expected a LinearController, got {type(controller).__name__}")
    arrays = dict(
        Ak=controller.Ak, Bk=controller.Bk, Ck=controller.Ck, Dk=controller.Dk,
        dt=np.array(controller.dt), input_names=np.array(controller.input_names, dtype=str),
        output_names=np.array(controller.output_names, dtype=str), name=np.array(controller.name),
    )
    extra = getattr(controller, "file_arrays", None)   # a controller's own data beside Ak..Dk (e.g. an MPC's)
    if callable(extra):
        arrays.update({k: v for k, v in extra().items() if k not in arrays})
    return save_npz(path, arrays, schema=SCHEMA, metadata=metadata, error=ControllerError)


def load_controller_file(path: str | os.PathLike) -> tuple[LinearController, dict]:
    """Read a ``workbench.controller/1`` file: ``(controller, metadata)``."""
    content = load_npz(path, schema=SCHEMA, error=ControllerError, what="controller file")
    data = content.arrays
    missing = [k for k in (*_ARRAYS, "dt") if k not in data]
    if missing:
        raise ControllerError(f"{path}: missing arrays {missing} required by {SCHEMA}")
    try:
        K = LinearController(
            data["Ak"], data["Bk"], data["Ck"], data["Dk"], float(data["dt"]),
            [str(s) for s in data["input_names"]] if "input_names" in data else None,
            [str(s) for s in data["output_names"]] if "output_names" in data else None,
            str(data["name"]) if "name" in data else "controller",
        )
    except WorkbenchError as exc:
        raise ControllerError(f"{path}: {exc}") from exc
    return K, content.metadata


def load_controller(path: str | os.PathLike) -> LinearController:
    """Read the controller stored by :func:`save_controller`."""
    return load_controller_file(path)[0]
