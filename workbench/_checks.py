"""Small input checks shared by the public constructors (numpy in, clear errors out)."""

from __future__ import annotations

import numpy as np

from .errors import WorkbenchError


def as_real_array(
    value, name: str, ndim: int | tuple[int, ...], error: type[WorkbenchError]
) -> np.ndarray:
    """Return ``value`` as a finite float array with ``ndim`` dimensions, or raise ``error``."""
    try:
        arr = np.asarray(value, dtype=float)
    except (TypeError, ValueError) as exc:
        raise error(f"{name}: expected a real numeric array, got {type(value).__name__}") from exc
    dims = (ndim,) if isinstance(ndim, int) else ndim
    if arr.ndim not in dims:
        raise error(f"{name}: expected a {' or '.join(map(str, dims))}-D array, got shape {arr.shape}")
    if not np.all(np.isfinite(arr)):
        bad = int(np.size(arr) - np.count_nonzero(np.isfinite(arr)))
        raise error(f"{name}: expected finite values, found {bad} NaN/Inf entries")
    return arr


def check_shape(arr: np.ndarray, shape: tuple, name: str, error: type[WorkbenchError]) -> None:
    """Raise ``error`` unless ``arr.shape`` matches ``shape`` (``None`` matches any length)."""
    ok = arr.ndim == len(shape) and all(s is None or s == a for s, a in zip(shape, arr.shape))
    if not ok:
        want = "(" + ", ".join("n" if s is None else str(s) for s in shape) + ")"
        raise error(f"{name}: expected shape {want}, got {arr.shape}")


def names(value, n: int, default_prefix: str, name: str, error: type[WorkbenchError]) -> tuple[str, ...]:
    """Return ``n`` signal names (defaults ``prefix1..prefixN``), or raise ``error``."""
    if value is None:
        return tuple(f"{default_prefix}{i + 1}" for i in range(n))
    out = tuple(str(v) for v in value)
    if len(out) != n:
        raise error(f"{name}: expected {n} names, got {len(out)}")
    return out
