"""File output and the one NPZ file format helper (foundation layer).

:func:`atomic_write` makes every file the workbench writes appear whole or not at all: a
reader never sees a half-written file, a crash never truncates an existing one.

:func:`save_npz` / :func:`load_npz` are the container of every NPZ file format of the
package (``workbench.model/1``, ``workbench.controller/1``, ``workbench.dataset/1``): named
arrays plus two reserved entries, ``schema`` (a scalar string naming the format and its
version) and ``metadata`` (a scalar string holding a JSON object). Reading never unpickles;
it checks the schema, parses the metadata and raises the caller's error class with a message
that names the field, the file, what was expected and what was found.

Examples
--------
>>> import os, tempfile
>>> import numpy as np
>>> path = os.path.join(tempfile.mkdtemp(), "x.npz")
>>> _ = save_npz(path, {"a": np.arange(3)}, schema="example/1", metadata={"note": "hi"})
>>> content = load_npz(path, schema="example/1")
>>> content.arrays["a"].tolist(), content.metadata
([0, 1, 2], {'note': 'hi'})
>>> load_npz(path, schema="example/2")
Traceback (most recent call last):
...
workbench.errors.WorkbenchError: schema: expected 'example/2' in '...x.npz', got 'example/1'
"""

from __future__ import annotations

import json
import os
import tempfile
import zipfile
import zlib
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import IO, Any

import numpy as np

from .errors import WorkbenchError

__all__ = ["atomic_write", "atomic_write_text", "NpzContent", "save_npz", "write_npz", "load_npz", "to_json",
           "json_number", "jsonable", "dumps_json"]

SCHEMA_KEY = "schema"
METADATA_KEY = "metadata"
_RESERVED = (SCHEMA_KEY, METADATA_KEY)


def atomic_write(path: str | os.PathLike, write: Callable[[IO[bytes]], object]) -> Path:
    """Call ``write(fileobj)`` on a temporary file beside ``path``, then rename it into place."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    try:
        with os.fdopen(fd, "wb") as fh:
            write(fh)
            fh.flush()
            os.fsync(fh.fileno())
        umask = os.umask(0)
        os.umask(umask)
        os.chmod(tmp, 0o666 & ~umask)  # mkstemp creates 0600; give the file normal permissions
        os.replace(tmp, path)
    except BaseException:
        try:
            os.unlink(tmp)
        except FileNotFoundError:
            pass
        raise
    return path


def atomic_write_text(path: str | os.PathLike, text: str) -> Path:
    """Write ``text`` (UTF-8) to ``path`` atomically."""
    return atomic_write(path, lambda fh: fh.write(text.encode("utf-8")))


def json_number(x) -> float | None:
    """A JSON number: ``None`` for ``None``, NaN and infinity, else ``float(x)``.

    >>> json_number(float("nan")), json_number(3), json_number(None), json_number(-float("inf"))
    (None, 3.0, None, None)
    """
    return None if x is None else jsonable(float(x))


def jsonable(value: Any) -> Any:
    """``value`` as plain JSON values: the one JSON sanitiser of the package.

    Mappings become dicts with string keys, tuples, lists and arrays become lists, numpy
    scalars Python ones, paths strings; a float that is not finite (NaN, +-infinity) becomes
    ``None`` (JSON ``null``), so ``json.dumps(jsonable(v), allow_nan=False)`` always succeeds
    for numbers. Anything else is returned as it is.

    Examples
    --------
    >>> jsonable({"a": np.array([1.0, np.inf]), 2: (np.int64(3), np.nan, True)})
    {'a': [1.0, None], '2': [3, None, True]}
    """
    if isinstance(value, Mapping):
        return {str(k): jsonable(v) for k, v in value.items()}
    if isinstance(value, np.ndarray):
        return jsonable(value.tolist())
    if isinstance(value, (list, tuple)):
        return [jsonable(v) for v in value]
    if isinstance(value, (bool, np.bool_)):
        return bool(value)
    if isinstance(value, (int, np.integer)):
        return int(value)
    if isinstance(value, (float, np.floating)):
        return float(value) if np.isfinite(value) else None
    if isinstance(value, Path):
        return str(value)
    return value


# -- NPZ files ------------------------------------------------------------------------------
def _json_default(obj: Any) -> Any:
    if isinstance(obj, np.ndarray):
        return obj.tolist()
    if isinstance(obj, np.generic):
        return obj.item()
    if isinstance(obj, Path):
        return str(obj)
    raise TypeError(f"{type(obj).__name__} is not JSON serialisable")


def dumps_json(obj: Any, **kw: Any) -> str:
    """The JSON text of ``obj`` after :func:`jsonable` (never NaN or Infinity in the text)."""
    return json.dumps(jsonable(obj), allow_nan=False, **kw)


def to_json(metadata: Mapping[str, Any] | None, *, error: type[WorkbenchError] = WorkbenchError) -> str:
    """The JSON text of a metadata mapping (numpy scalars and arrays, paths converted).

    Raises ``error`` naming ``metadata`` if it is not a mapping or holds values JSON cannot
    represent (objects, NaN, infinity).
    """
    if metadata is not None and not isinstance(metadata, Mapping):
        raise error(f"metadata: expected a mapping (JSON object), got {type(metadata).__name__}")
    try:
        return json.dumps(dict(metadata or {}), default=_json_default, allow_nan=False)
    except (TypeError, ValueError) as exc:
        raise error(f"metadata: expected JSON-serialisable values, {exc}") from exc


def _npz_arrays(arrays: Mapping[str, Any], schema: str, metadata: Mapping[str, Any] | None,
                error: type[WorkbenchError]) -> dict[str, np.ndarray]:
    out: dict[str, np.ndarray] = {SCHEMA_KEY: np.array(str(schema))}
    for name, value in arrays.items():
        if not isinstance(name, str) or not name or "/" in name or name in _RESERVED:
            raise error(f"arrays: expected non-empty names without '/' other than {list(_RESERVED)}, got {name!r}")
        arr = np.asarray(value)
        if arr.dtype.kind not in "biufcUS":
            raise error(f"{name}: expected a numeric, boolean or string array, got dtype {arr.dtype}")
        out[name] = arr
    out[METADATA_KEY] = np.array(to_json(metadata, error=error))
    return out


def write_npz(fh: IO[bytes], arrays: Mapping[str, Any], *, schema: str, metadata: Mapping[str, Any] | None = None,
              compressed: bool = True, error: type[WorkbenchError] = WorkbenchError) -> None:
    """Write ``arrays``, the ``schema`` tag and the JSON ``metadata`` as an NPZ archive to ``fh``.

    The file-object half of :func:`save_npz`, for writers that pick among several formats
    inside one :func:`atomic_write`.
    """
    content = _npz_arrays(arrays, schema, metadata, error)
    (np.savez_compressed if compressed else np.savez)(fh, **content)  # type: ignore[arg-type]


def save_npz(path: str | os.PathLike, arrays: Mapping[str, Any], *, schema: str,
             metadata: Mapping[str, Any] | None = None, compressed: bool = True,
             error: type[WorkbenchError] = WorkbenchError) -> Path:
    """Write an NPZ file of format ``schema`` atomically and return its path.

    Parameters
    ----------
    path : str or PathLike
        Output file (``.npz``).
    arrays : mapping of str to array_like
        Named arrays (numeric, boolean or strings; no objects). ``schema`` and ``metadata``
        are reserved names.
    schema : str
        Format tag stored as the scalar string entry ``schema``, e.g. ``"workbench.model/1"``.
    metadata : mapping, optional
        JSON-serialisable information, stored as the JSON string entry ``metadata``.
    compressed : bool
        Deflate the arrays (default); loading is the same either way.
    error : WorkbenchError subclass
        Raised (naming the argument) on a bad name, array or metadata; nothing is written then.
    """
    content = _npz_arrays(arrays, schema, metadata, error)  # validate before touching the disk
    save = np.savez_compressed if compressed else np.savez
    return atomic_write(path, lambda fh: save(fh, **content))  # type: ignore[arg-type]


@dataclass(frozen=True)
class NpzContent:
    """What :func:`load_npz` read: the arrays (without ``schema`` / ``metadata``) and the metadata."""

    arrays: dict[str, np.ndarray]
    metadata: dict[str, Any]


def _text(a: np.ndarray) -> str | None:
    """The string of a one-element string array, else ``None``."""
    return str(a.reshape(-1)[0]) if a.size == 1 and a.dtype.kind in "US" else None


def load_npz(path: str | os.PathLike, *, schema: str, error: type[WorkbenchError] = WorkbenchError,
             what: str = "file") -> NpzContent:
    """Read an NPZ file written by :func:`save_npz` (or by hand) and check its ``schema``.

    Parameters
    ----------
    path : str or PathLike
        The file.
    schema : str
        The format tag the file must carry.
    error : WorkbenchError subclass
        Raised when the file is missing or unreadable (message starting ``path:``), its
        ``schema`` entry is missing or different (``schema:``, naming the expected and found
        tags) or its ``metadata`` is not a JSON object (``metadata:``); every message names
        the file.
    what : str
        What the file is, for messages (``"model file"``, ``"dataset"``...).

    Returns
    -------
    NpzContent
        ``arrays`` (every entry but ``schema`` and ``metadata``) and ``metadata`` (a dict,
        empty if the file has none).
    """
    src = str(path)
    unreadable = f"path: cannot read {src!r}: not a readable {schema} NPZ file, could not read it as a {what}"
    try:
        npz = np.load(path, allow_pickle=False)
    except FileNotFoundError:
        raise error(f"path: no {what} at {src!r} (no such file)") from None
    except (OSError, ValueError, EOFError, zipfile.BadZipFile) as exc:
        raise error(f"{unreadable} ({exc})") from exc
    if not isinstance(npz, np.lib.npyio.NpzFile):
        raise error(f"{unreadable} (a single .npy array, not an .npz archive)")
    try:
        with npz:
            raw = {k: npz[k] for k in npz.files}
    except (OSError, ValueError, EOFError, KeyError, zipfile.BadZipFile, zlib.error) as exc:
        raise error(f"{unreadable} ({exc})") from exc
    if SCHEMA_KEY not in raw:
        raise error(f"schema: missing from {src!r}, expected {schema!r} (not a {what})")
    found = _text(raw.pop(SCHEMA_KEY))
    if found != schema:
        raise error(f"schema: expected {schema!r} in {src!r}, got {found if found is not None else 'a non-string'!r}")
    metadata: dict[str, Any] = {}
    if METADATA_KEY in raw:
        entry = raw.pop(METADATA_KEY)
        text = _text(entry)
        if text is None:
            raise error(f"metadata: expected a JSON object string in {src!r}, got an array of dtype {entry.dtype} "
                        f"and shape {entry.shape}")
        try:
            metadata = json.loads(text)
        except json.JSONDecodeError as exc:
            raise error(f"metadata: expected a JSON object string in {src!r}, got {text[:60]!r} ({exc})") from exc
        if not isinstance(metadata, dict):
            raise error(f"metadata: expected a JSON object in {src!r}, got {type(metadata).__name__}")
    return NpzContent(raw, metadata)
