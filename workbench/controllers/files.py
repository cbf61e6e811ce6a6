"""Controller files: ``workbench.controller/1`` (NPZ), see ``docs/controller.md``.

Arrays ``Ak, Bk, Ck, Dk`` (float), ``dt`` (scalar, s), ``input_names`` / ``output_names``
(string arrays), ``name`` and ``schema`` (scalar strings); optionally ``metadata`` (a JSON
string). Files are written atomically.
"""

from __future__ import annotations

import io
import json
import os
import zipfile
from pathlib import Path

import numpy as np

from ..errors import ControllerError, WorkbenchError
from ..io import atomic_write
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
    try:
        meta = json.dumps(metadata or {})
    except TypeError as exc:
        raise ControllerError(f"metadata: expected JSON-serialisable values ({exc})") from exc
    payload = dict(
        schema=np.array(SCHEMA), Ak=controller.Ak, Bk=controller.Bk, Ck=controller.Ck, Dk=controller.Dk,
        dt=np.array(controller.dt), input_names=np.array(controller.input_names, dtype=str),
        output_names=np.array(controller.output_names, dtype=str), name=np.array(controller.name),
        metadata=np.array(meta),
    )

    def write(fh):
        buf = io.BytesIO()
        np.savez(buf, **payload)
        fh.write(buf.getvalue())

    return atomic_write(path, write)


def load_controller_file(path: str | os.PathLike) -> tuple[LinearController, dict]:
    """Read a ``workbench.controller/1`` file: ``(controller, metadata)``."""
    path = Path(path)
    if not path.is_file():
        raise ControllerError(f"{path}: expected a controller file (.npz), no such file")
    try:
        with np.load(path, allow_pickle=False) as npz:
            data = {k: npz[k] for k in npz.files}
    except (OSError, ValueError, zipfile.BadZipFile, EOFError) as exc:
        raise ControllerError(f"{path}: expected a controller file (NPZ, {SCHEMA}), could not read it ({exc})") from exc
    schema = str(data.get("schema", ""))
    if schema != SCHEMA:
        raise ControllerError(f"{path}: expected schema {SCHEMA!r}, got {schema or 'none'!r}")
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
    try:
        meta = json.loads(str(data["metadata"])) if "metadata" in data else {}
    except json.JSONDecodeError as exc:
        raise ControllerError(f"{path}: metadata: expected a JSON string ({exc})") from exc
    return K, meta


def load_controller(path: str | os.PathLike) -> LinearController:
    """Read the controller stored by :func:`save_controller`."""
    return load_controller_file(path)[0]
