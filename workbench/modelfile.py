"""Model files, schema ``workbench.model/1`` (NPZ; described in ``docs/model.md``).

A model file holds one :class:`~workbench.models.StateSpaceModel` (``A``, ``B``, ``C``,
``D``, ``dt`` with ``0`` for continuous time, optional ``input_delay`` in seconds, signal
names), optional extra named arrays (for example modal parameters and their standard
deviations stored beside ``A, B, C, D``) and a JSON metadata string. Files are written
atomically and read without pickles, by the package's one NPZ container
(:func:`workbench.io.save_npz` / :func:`workbench.io.load_npz`).

Examples
--------
>>> import numpy as np, tempfile, os
>>> m = StateSpaceModel([[0.0, 1.0], [0.0, 0.0]], [[0.0], [1.0]], [[1.0, 0.0]], [[0.0]])
>>> path = os.path.join(tempfile.mkdtemp(), "m.npz")
>>> _ = save_model(path, m, extras={"omega": np.zeros(1)}, metadata={"source": "doctest"})
>>> model, extras, meta = load_model_file(path)
>>> model.n_states, list(extras), meta["source"]
(2, ['omega'], 'doctest')
"""

from __future__ import annotations

import os
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np

from .errors import ModelError
from .io import load_npz, save_npz
from .models import StateSpaceModel

__all__ = ["SCHEMA", "save_model", "load_model", "load_model_file", "model_fs"]

SCHEMA = "workbench.model/1"
_CORE = ("A", "B", "C", "D", "dt", "input_delay", "input_names", "output_names")
_EXTRA = "extra."


def save_model(
    path: str | os.PathLike,
    model: StateSpaceModel,
    extras: Mapping[str, Any] | None = None,
    metadata: Mapping[str, Any] | None = None,
    *,
    fs: float | None = None,
) -> Path:
    """Write ``model`` (plus optional extra arrays and JSON metadata) to ``path`` atomically.

    Parameters
    ----------
    path : str or PathLike
        Output file (``.npz``).
    model : StateSpaceModel
        Continuous (``dt = 0``) or discrete model.
    extras : mapping of str to array_like, optional
        Extra named arrays (numeric, boolean or strings; no objects).
    metadata : mapping, optional
        JSON-serialisable information.
    fs : float, optional
        Sample rate (Hz) of the data the model describes, stored as ``metadata["fs"]`` (read
        it back with :func:`model_fs`). Default: ``metadata["fs"]`` if given, else ``1 / dt``
        of a discrete model; a continuous model without it stores none.

    Returns
    -------
    Path
    """
    if not isinstance(model, StateSpaceModel):
        raise ModelError(f"model: expected a StateSpaceModel, got {type(model).__name__}")
    meta = dict(metadata or {})
    if fs is None:
        fs = meta.get("fs", 1.0 / model.dt if model.is_discrete else None)
    if fs is not None:
        fs = _check_fs(fs, "fs")
        if model.is_discrete and not np.isclose(fs * model.dt, 1.0, rtol=1e-9):
            raise ModelError(f"fs: expected 1/dt = {1.0 / model.dt:g} Hz for a discrete model, got {fs:g}")
        meta["fs"] = fs
    arrays: dict[str, np.ndarray] = {
        "A": model.A, "B": model.B, "C": model.C, "D": model.D,
        "dt": np.array(float(model.dt)),
        "input_delay": np.asarray(model.input_delay, float),
        "input_names": np.array(list(model.input_names), dtype=str),
        "output_names": np.array(list(model.output_names), dtype=str),
    }
    for name, value in (extras or {}).items():
        if not isinstance(name, str) or not name or "/" in name:
            raise ModelError(f"extras: expected non-empty string names without '/', got {name!r}")
        arr = np.asarray(value)
        if arr.dtype.kind not in "biufcUS":
            raise ModelError(f"extras[{name!r}]: expected a numeric, boolean or string array, got dtype {arr.dtype}")
        arrays[_EXTRA + name] = arr
    return save_npz(path, arrays, schema=SCHEMA, metadata=meta, error=ModelError)


def _check_fs(fs: Any, what: str) -> float:
    try:
        value = float(fs)
    except (TypeError, ValueError):
        raise ModelError(f"{what}: expected a sample rate > 0 Hz, got {fs!r}") from None
    if isinstance(fs, bool) or not (np.isfinite(value) and value > 0):
        raise ModelError(f"{what}: expected a sample rate > 0 Hz, got {fs!r}")
    return value


def model_fs(source: str | os.PathLike | Mapping[str, Any], model: StateSpaceModel | None = None) -> float | None:
    """The sample rate (Hz) stored with a model: a model file's ``metadata["fs"]``, else
    ``1 / dt`` of its discrete model, else None (a continuous model saved without one).

    Parameters
    ----------
    source : str, PathLike or mapping
        A ``workbench.model/1`` file, or the metadata read from one (then pass ``model``
        for the ``1 / dt`` fallback).
    model : StateSpaceModel, optional
        The file's model, when ``source`` is metadata.

    Examples
    --------
    >>> import tempfile, os
    >>> m = StateSpaceModel([[0.5]], [[1.0]], [[1.0]], [[0.0]], dt=1 / 2000)
    >>> path = save_model(os.path.join(tempfile.mkdtemp(), "d.npz"), m)
    >>> model_fs(path)
    2000.0
    """
    if isinstance(source, Mapping):
        meta = source
    else:
        model, _, meta = load_model_file(source)
    fs = (meta or {}).get("fs")
    if fs is not None:
        return _check_fs(fs, "metadata['fs']")
    if model is not None and model.is_discrete:
        return 1.0 / model.dt
    return None


def _get(raw, key: str, src: str) -> np.ndarray:
    if key not in raw:
        raise ModelError(f"{key}: missing from the model file {src} (schema {SCHEMA} needs it)")
    return raw[key]


def load_model_file(path: str | os.PathLike) -> tuple[StateSpaceModel, dict[str, np.ndarray], dict]:
    """Read a ``workbench.model/1`` file: ``(model, extras, metadata)``.

    Raises
    ------
    ModelError
        Unreadable file, wrong or missing schema, a missing field or bad shapes (the message
        names the field).
    """
    src = str(path)
    content = load_npz(path, schema=SCHEMA, error=ModelError, what="model file")
    raw = content.arrays
    mats = {k: _get(raw, k, src) for k in ("A", "B", "C", "D", "dt")}
    dt = mats["dt"]
    if dt.shape != () or dt.dtype.kind not in "iuf":
        raise ModelError(
            f"dt: expected a scalar sample time in seconds (0 = continuous), got {dt.dtype} shape {dt.shape}"
        )
    for k in ("A", "B", "C", "D"):
        if mats[k].dtype.kind not in "biuf":
            raise ModelError(f"{k}: expected a real numeric matrix, got dtype {mats[k].dtype}")
    delay = raw.get("input_delay")
    names = {}
    for k in ("input_names", "output_names"):
        v = raw.get(k)
        if v is not None and (v.ndim != 1 or v.dtype.kind not in "US"):
            raise ModelError(f"{k}: expected a 1-D array of strings, got dtype {v.dtype} shape {v.shape}")
        names[k] = None if v is None else [str(s) for s in v]
    model = StateSpaceModel(mats["A"], mats["B"], mats["C"], mats["D"], float(dt), delay,
                            names["input_names"], names["output_names"])
    extras = {k[len(_EXTRA):]: v for k, v in raw.items() if k.startswith(_EXTRA)}
    unknown = [k for k in raw if k not in _CORE and not k.startswith(_EXTRA)]
    if unknown:
        raise ModelError(
            f"{unknown[0]}: unknown field in the model file {src} (extra arrays are stored as '{_EXTRA}NAME')"
        )
    return model, extras, content.metadata


def load_model(path: str | os.PathLike) -> StateSpaceModel:
    """Read the :class:`StateSpaceModel` of a ``workbench.model/1`` file (extras ignored)."""
    return load_model_file(path)[0]
