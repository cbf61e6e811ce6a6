"""Parameter checks shared by the stage effects (:mod:`workbench.effects`) and the stage.

Every failure raises :class:`ConfigError` naming the parameter (``effect.key``), what was
expected and what was given.
"""

from __future__ import annotations

import numpy as np

from ._checks import real_number
from .errors import ConfigError
from .models import ModalModel

__all__ = ["check_scalar", "check_vector", "per_channel", "check_label", "resolve_rigid_axis",
           "resolve_flexible_mode"]


def check_scalar(value, name: str, *, low: float | None = None, strict: bool = False,
                 high: float | None = None) -> float:
    """A finite real number (not a bool or a string), at least ``low`` (above it if ``strict``)
    and at most ``high`` (:func:`workbench._checks.real_number`)."""
    return real_number(value, name, ConfigError, low=low, strict=strict, high=high)


def check_vector(value, name: str, *, low: float | None = None, strict: bool = False) -> np.ndarray:
    """A scalar or 1-D float array (read-only), checked element-wise against ``low``."""
    try:
        arr = np.array(value, dtype=float)
    except (TypeError, ValueError):
        raise ConfigError(f"{name}: expected a number or a sequence of numbers, got {value!r}") from None
    if arr.ndim > 1 or arr.size == 0:
        raise ConfigError(f"{name}: expected a scalar or a 1-D sequence, got shape {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise ConfigError(f"{name}: expected finite values, got {arr.tolist()}")
    if low is not None and np.any(arr <= low if strict else arr < low):
        raise ConfigError(f"{name}: expected values {'>' if strict else '>='} {low:g}, got {arr.tolist()}")
    arr.setflags(write=False)
    return arr


def per_channel(arr: np.ndarray, n: int, name: str, what: str) -> np.ndarray:
    """Broadcast a validated scalar/vector parameter to ``n`` channels."""
    if arr.ndim == 0:
        return np.full(n, float(arr))
    if arr.shape != (n,):
        raise ConfigError(f"{name}: expected a scalar or {n} values (one per {what}), got {arr.size}")
    return arr.astype(float).copy()


def check_label(value, name: str) -> str | int:
    """A mode or axis given by name (stripped, non-empty) or by integer index (not a bool)."""
    if isinstance(value, (bool, np.bool_)):
        raise ConfigError(f"{name}: expected a name or an integer index, got {value!r}")
    if isinstance(value, (int, np.integer)):
        return int(value)
    if isinstance(value, str) and value.strip():
        return value.strip()
    raise ConfigError(f"{name}: expected a name or an integer index, got {value!r}")


def resolve_rigid_axis(model: ModalModel, axis: str | int, name: str) -> int:
    """Index (into the model's modes) of the rigid-body mode ``axis`` (name or 0-based rigid index)."""
    return _resolve_mode(model, "rigid", "rigid-body", axis, name)


def resolve_flexible_mode(model: ModalModel, mode: str | int, name: str) -> int:
    """Index (into the model's modes) of flexible mode ``mode`` (name or 0-based flexible index)."""
    return _resolve_mode(model, "flexible", "flexible", mode, name)


def _resolve_mode(model: ModalModel, kind: str, label: str, key: str | int, name: str) -> int:
    """Index of the mode of ``kind`` given by name or by 0-based index among that kind."""
    idx = [int(i) for i in model.indices(kind)]
    names = [model.mode_names[i] for i in idx]
    if isinstance(key, int):
        if 0 <= key < len(idx):
            return idx[key]
    elif key in names:
        return idx[names.index(key)]
    raise ConfigError(f"{name}: expected a {label} mode, one of {names} or 0..{len(idx) - 1}, got {key!r}")
