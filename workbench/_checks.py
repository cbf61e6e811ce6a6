"""Small input checks shared by the public constructors (numpy in, clear errors out)."""

from __future__ import annotations

from typing import Any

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


def _is_real(value: Any) -> bool:
    """A real number's type: Python or numpy, not a bool (nor a string)."""
    return isinstance(value, (int, float, np.integer, np.floating)) and not isinstance(value, (bool, np.bool_))


def is_number(value: Any) -> bool:
    """Whether ``value`` is a finite real number (Python or numpy; not a bool, not a string).

    Examples
    --------
    >>> is_number(2), is_number(1.5), is_number(True), is_number("1.5"), is_number(float("inf"))
    (True, True, False, False, False)
    """
    return _is_real(value) and bool(np.isfinite(value))


def integer(value: Any, name: str, error: type[WorkbenchError], *, low: int | None = None) -> int:
    """``value`` as an int, or raise ``error`` naming ``name``: the one integer check of the package.

    An integer (Python or numpy) or a float with an integral value (a count read from a file),
    not a bool or a string, at least ``low``.

    Examples
    --------
    >>> integer(4.0, "period", WorkbenchError, low=4)
    4
    >>> integer(2.5, "period", WorkbenchError)
    Traceback (most recent call last):
    ...
    workbench.errors.WorkbenchError: period: expected an integer, got 2.5
    """
    if not is_number(value) or float(value) != int(value) or (low is not None and value < low):
        raise error(f"{name}: expected an integer{'' if low is None else f' >= {low}'}, got {value!r}")
    return int(value)


def real_number(value, name: str, error: type[WorkbenchError], *, low: float | None = None, strict: bool = False,
                high: float | None = None, allow_inf: bool = False) -> float:
    """``value`` as a float, or raise ``error`` naming ``name``: the one scalar check of the package.

    A real number (Python or numpy, not a bool and not a string), finite unless ``allow_inf``,
    at least ``low`` (above it if ``strict``) and at most ``high``.

    Examples
    --------
    >>> real_number(2, "gain", WorkbenchError, low=0.0, strict=True)
    2.0
    >>> real_number(True, "gain", WorkbenchError)
    Traceback (most recent call last):
    ...
    workbench.errors.WorkbenchError: gain: expected a number, got True
    """
    if not _is_real(value):
        raise error(f"{name}: expected a number, got {value!r}")
    v = float(value)
    if np.isnan(v) or (np.isinf(v) and not allow_inf):
        raise error(f"{name}: expected a finite number, got {value!r}")
    if low is not None and (v <= low if strict else v < low):
        raise error(f"{name}: expected a value {'>' if strict else '>='} {low:g}, got {v:g}")
    if high is not None and v > high:
        raise error(f"{name}: expected a value <= {high:g}, got {v:g}")
    return v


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
