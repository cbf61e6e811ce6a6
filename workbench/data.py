"""Measured or simulated experiment data: the :class:`Dataset` type and its file formats.

A dataset holds, for ``n_experiments`` experiments of ``n_samples`` samples each at the
sampling frequency ``fs`` (Hz):

* ``r`` ``(n_exp, n_samples, n_r)``: the excitation (the paper's Figure 3 ``r1`` added at
  the plant input, ``r_entry="input"``, or ``r2`` added at the setpoint,
  ``r_entry="reference"``);
* ``u`` ``(n_exp, n_samples, m)``: the plant input actually applied;
* ``y`` ``(n_exp, n_samples, l)``: the measured plant output.

Open-loop data is stored with ``r = u`` and ``r_entry="input"`` (with no controller the
excitation added at the plant input *is* the plant input); :meth:`Dataset.open_loop`
builds it. The on-disk format ``workbench.dataset/1`` (NPZ, MATLAB ``.mat`` and a CSV
variant for one experiment) is described in ``docs/dataset.md``.
"""

from __future__ import annotations

import dataclasses
import json
import os
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal, NamedTuple

import numpy as np

from . import _dataset_files as _files
from ._checks import integer
from ._dataset_files import SCHEMA
from .errors import DatasetError
from .io import atomic_write, to_json

__all__ = [
    "SCHEMA",
    "Dataset",
    "Periods",
    "REntry",
    "load_dataset",
    "save_dataset",
    "output_kind",
    "OUTPUT_KINDS",
]

REntry = Literal["input", "reference"]
_R_ENTRIES = ("input", "reference")
_SIGNALS = ("r", "u", "y")


class Periods(NamedTuple):
    """Period-wise views of a periodic dataset, each ``(n_exp, n_periods, period, n)``."""

    r: np.ndarray
    u: np.ndarray
    y: np.ndarray


def _signal(value: Any, name: str) -> np.ndarray:
    """Return a signal as a read-only, C-contiguous ``(n_exp, n_samples, n)`` float copy."""
    if value is None:
        raise DatasetError(f"{name}: expected an array (n_experiments, n_samples, n_signals), got None")
    try:
        arr = np.array(value, dtype=float)  # always a copy: the dataset owns its arrays
    except (TypeError, ValueError) as exc:
        raise DatasetError(f"{name}: expected a real numeric array, got {type(value).__name__}") from exc
    if arr.ndim == 2:
        arr = arr[np.newaxis]
    if arr.ndim != 3:
        raise DatasetError(
            f"{name}: expected a 3-D array (n_experiments, n_samples, n_signals) or a 2-D array "
            f"(n_samples, n_signals) for one experiment, got shape {arr.shape}"
        )
    if arr.size == 0:
        raise DatasetError(f"{name}: expected a non-empty array, got shape {arr.shape}")
    finite = np.isfinite(arr)
    if not finite.all():
        idx = tuple(int(i) for i in np.argwhere(~finite)[0])
        bad = int(arr.size - np.count_nonzero(finite))
        raise DatasetError(
            f"{name}: expected finite values, found {arr[idx]} at (experiment, sample, signal) = "
            f"{idx} ({bad} NaN/Inf entries in total)"
        )
    arr = np.ascontiguousarray(arr)
    arr.setflags(write=False)
    return arr


def _signal_names(value: Any, n: int, prefix: str, name: str) -> tuple[str, ...]:
    if value is None:
        return tuple(f"{prefix}{i + 1}" for i in range(n))
    if isinstance(value, str):
        value = [value]
    out = tuple(str(v) for v in value)
    if len(out) != n:
        raise DatasetError(f"{name}: expected {n} names (one per signal), got {len(out)}: {list(out)}")
    dup = sorted({v for v in out if out.count(v) > 1})
    if dup:
        raise DatasetError(f"{name}: expected distinct names, got duplicates {dup}")
    return out


@dataclass(frozen=True, eq=False, repr=False)
class Dataset:
    """Time-domain data of one or more experiments on a plant, in or out of a loop.

    Parameters
    ----------
    fs : float
        Sampling frequency in Hz (> 0).
    r, u, y : array_like
        Excitation ``(n_exp, n_samples, n_r)``, plant input ``(n_exp, n_samples, m)`` and
        plant output ``(n_exp, n_samples, l)``, in stage units. A 2-D array
        ``(n_samples, n)`` is one experiment and is promoted to 3-D. The arrays are copied
        and stored read-only.
    period : int
        Samples per period of a periodic excitation, or ``0`` if not periodic. When
        ``> 0`` the record must hold a whole number (at least two) of periods, or exactly one
        in each of several experiments: the *realizations* of a multisine (e.g. random-phase
        realizations recorded one after the other, each cut after its lead-in with
        :meth:`samples`), whose FRF noise then comes from the spread across them
        (:func:`workbench.frf.estimate_frf`).
    input_names, output_names, reference_names : sequence of str, optional
        Signal names; defaults ``u1..``, ``y1..``, ``r1..``.
    r_entry : {"input", "reference"} or None
        Where ``r`` enters the loop: ``"input"`` added to the plant input (Figure 3 ``r1``;
        also used for open-loop data, where ``r = u``), ``"reference"`` added to the
        setpoint (``r2``; the controller sees ``y - r``), ``None`` if unknown.
    metadata : dict
        Free JSON-serialisable information (stored as a deep copy).

    Examples
    --------
    >>> rng = np.random.default_rng(0)
    >>> r = rng.standard_normal((2, 400, 1))
    >>> ds = Dataset(fs=1000.0, r=r, u=r, y=0.5 * r, period=100, r_entry="input")
    >>> ds.n_experiments, ds.n_samples, ds.n_periods, ds.periods().y.shape
    (2, 400, 4, (2, 4, 100, 1))
    """

    fs: float
    r: np.ndarray
    u: np.ndarray
    y: np.ndarray
    period: int = 0
    input_names: Sequence[str] | None = None
    output_names: Sequence[str] | None = None
    reference_names: Sequence[str] | None = None
    r_entry: REntry | None = None
    metadata: dict = field(default_factory=dict)

    def __post_init__(self) -> None:
        try:
            fs = float(self.fs)
        except (TypeError, ValueError) as exc:
            raise DatasetError(f"fs: expected a sampling frequency > 0 Hz, got {self.fs!r}") from exc
        if not (np.isfinite(fs) and fs > 0):
            raise DatasetError(f"fs: expected a sampling frequency > 0 Hz, got {self.fs!r}")
        if self.r is None or np.size(self.r) == 0:
            got = "None" if self.r is None else f"an empty array of shape {np.shape(self.r)}"
            raise DatasetError(
                "r: expected the excitation (n_experiments, n_samples, n_r), got "
                f"{got}; for open-loop data use r = u with r_entry='input' (Dataset.open_loop)"
            )
        sig = {k: _signal(getattr(self, k), k) for k in _SIGNALS}
        n_exp, n_samples = sig["r"].shape[:2]
        for k in ("u", "y"):
            if sig[k].shape[0] != n_exp:
                raise DatasetError(
                    f"{k}: expected {n_exp} experiments (as r), got {sig[k].shape[0]} (shape {sig[k].shape})"
                )
            if sig[k].shape[1] != n_samples:
                raise DatasetError(
                    f"{k}: expected {n_samples} samples (as r), got {sig[k].shape[1]} (shape {sig[k].shape})"
                )
        period = integer(self.period, "period", DatasetError)
        if period < 0:
            raise DatasetError(f"period: expected 0 (not periodic) or samples per period > 0, got {period}")
        if period > 0:
            if n_samples % period:
                raise DatasetError(
                    f"period: expected n_samples = {n_samples} to be a whole number of periods, got "
                    f"period = {period} ({n_samples / period:.6g} periods)"
                )
            if n_samples // period < 2 and n_exp < 2:
                raise DatasetError(
                    f"period: expected at least 2 periods, got {n_samples // period} "
                    f"(n_samples = {n_samples}, period = {period}), or several experiments of one period each "
                    "(the realizations of a multisine)"
                )
        r_entry = self.r_entry
        if r_entry is not None and r_entry not in _R_ENTRIES:
            raise DatasetError(f"r_entry: expected 'input', 'reference' or None, got {r_entry!r}")
        md = {} if self.metadata is None else self.metadata
        if not isinstance(md, dict):
            raise DatasetError(f"metadata: expected a dict, got {type(md).__name__}")
        md = json.loads(to_json(md, error=DatasetError))  # a deep copy holding plain JSON values
        for k, v in sig.items():
            object.__setattr__(self, k, v)
        object.__setattr__(self, "fs", fs)
        object.__setattr__(self, "period", period)
        object.__setattr__(self, "r_entry", r_entry)
        object.__setattr__(self, "metadata", md)
        object.__setattr__(
            self, "input_names", _signal_names(self.input_names, sig["u"].shape[2], "u", "input_names")
        )
        object.__setattr__(
            self, "output_names", _signal_names(self.output_names, sig["y"].shape[2], "y", "output_names")
        )
        object.__setattr__(
            self,
            "reference_names",
            _signal_names(self.reference_names, sig["r"].shape[2], "r", "reference_names"),
        )

    def __repr__(self) -> str:
        return (
            f"Dataset(fs={self.fs:g} Hz, n_experiments={self.n_experiments}, n_samples={self.n_samples}, "
            f"period={self.period}, r_entry={self.r_entry!r}, r={list(self.reference_names)}, "
            f"u={list(self.input_names)}, y={list(self.output_names)})"
        )

    # -- constructors --------------------------------------------------------------------
    @classmethod
    def open_loop(
        cls,
        fs: float,
        u,
        y,
        period: int = 0,
        input_names: Sequence[str] | None = None,
        output_names: Sequence[str] | None = None,
        metadata: dict | None = None,
    ) -> Dataset:
        """Open-loop data: ``r = u`` (excitation at the plant input), ``r_entry="input"``.

        ``metadata["loop"]`` is set to ``"open"`` unless given.

        Examples
        --------
        >>> u = np.sin(np.linspace(0, 20, 200))[:, None]
        >>> ds = Dataset.open_loop(100.0, u, 2 * u, input_names=["torque"], output_names=["acc"])
        >>> ds.r_entry, ds.reference_names, bool(np.array_equal(ds.r, ds.u))
        ('input', ('torque',), True)
        """
        md = dict(metadata or {})
        md.setdefault("loop", "open")
        u_arr = _signal(u, "u")
        ref_names = None if input_names is None else list(input_names)
        return cls(
            fs=fs,
            r=u_arr,
            u=u_arr,
            y=y,
            period=period,
            input_names=input_names,
            output_names=output_names,
            reference_names=ref_names,
            r_entry="input",
            metadata=md,
        )

    # -- sizes ---------------------------------------------------------------------------
    @property
    def n_experiments(self) -> int:
        return self.r.shape[0]

    @property
    def n_samples(self) -> int:
        return self.r.shape[1]

    @property
    def n_references(self) -> int:
        return self.r.shape[2]

    @property
    def n_inputs(self) -> int:
        return self.u.shape[2]

    @property
    def n_outputs(self) -> int:
        return self.y.shape[2]

    @property
    def n_periods(self) -> int:
        """Number of whole periods (``0`` if not periodic)."""
        return self.n_samples // self.period if self.period else 0

    @property
    def dt(self) -> float:
        """Sample time ``1 / fs`` in seconds."""
        return 1.0 / self.fs

    @property
    def t(self) -> np.ndarray:
        """Sample times ``k / fs`` in seconds, shape ``(n_samples,)``."""
        return np.arange(self.n_samples) / self.fs

    # -- views and changes ---------------------------------------------------------------
    def experiment(self, i: int) -> Dataset:
        """Experiment ``i`` (negative counts from the end) as a one-experiment dataset."""
        ii = integer(i, "i", DatasetError)
        if not -self.n_experiments <= ii < self.n_experiments:
            raise DatasetError(
                f"i: expected an experiment index in [{-self.n_experiments}, {self.n_experiments}), got {i}"
            )
        sl = slice(ii, ii + 1 if ii != -1 else None)
        return dataclasses.replace(self, r=self.r[sl], u=self.u[sl], y=self.y[sl])

    def samples(self, ranges, period: int | None = None) -> Dataset:
        """The samples ``ranges`` of every experiment: one ``(start, stop)`` (or a ``slice``) keeps
        that part of each experiment; several make each part an experiment of its own (in order:
        the parts of experiment 0, then of experiment 1, ...), e.g. the realizations of a
        multisine recorded one after the other, each after its own lead-in. A list of such lists,
        one per experiment, gives each experiment its own ranges (e.g. files whose lead-ins
        differ).

        ``start`` and ``stop`` count samples from 0 (``None``: the record's start or end;
        negative: from the end). The parts must be non-empty, inside the record, of one length
        and, for periodic data, a whole number of periods (``period``: of the parts, default
        ``self.period``; for a record whose whole length is not periodic). ``metadata["samples"]``
        records the ranges kept (as ``[start, stop]`` of the original record).

        Examples
        --------
        >>> r = np.arange(12.0)[:, None]
        >>> ds = Dataset.open_loop(10.0, r, 2 * r, period=2)
        >>> ds.samples([(4, None)]).n_samples, ds.samples([(0, 4), (6, 10)]).n_experiments
        (8, 2)
        >>> two = ds.samples([(0, 4), (6, 10)])
        >>> two.samples([[(0, 2)], [(2, 4)]]).u[:, :, 0].tolist()     # one range per experiment
        [[0.0, 1.0], [8.0, 9.0]]
        """
        items = [ranges] if isinstance(ranges, slice) or (isinstance(ranges, tuple) and len(ranges) == 2
                                                          and not isinstance(ranges[0], (tuple, slice))) else ranges
        if not items:
            raise DatasetError("samples: expected at least one range START:STOP, got none")
        per_experiment = all(isinstance(item, list) for item in items)
        if per_experiment and len(items) != self.n_experiments:
            raise DatasetError(f"samples: expected one group of ranges per experiment ({self.n_experiments}), got "
                               f"{len(items)}")
        groups = items if per_experiment else [items] * self.n_experiments
        n = self.n_samples
        parts: list[list[tuple[int, int]]] = []
        for group in groups:
            if not group:
                raise DatasetError("samples: expected at least one range START:STOP per experiment, got none")
            parts.append([])
            for item in group:
                lo, hi = (item.start, item.stop) if isinstance(item, slice) else item
                lo_i = 0 if lo is None else integer(lo, "samples", DatasetError)
                hi_i = n if hi is None else integer(hi, "samples", DatasetError)
                lo_i, hi_i = (lo_i + n if lo_i < 0 else lo_i), (hi_i + n if hi_i < 0 else hi_i)
                if not 0 <= lo_i < hi_i <= n:
                    raise DatasetError(f"samples: expected a range START:STOP with 0 <= START < STOP <= {n} (the "
                                       f"record's samples), got {lo}:{hi}")
                parts[-1].append((lo_i, hi_i))
        lengths = {b - a for group in parts for a, b in group}
        if len(lengths) != 1:
            raise DatasetError(f"samples: expected ranges of one length (each becomes an experiment), got lengths "
                               f"{[b - a for group in parts for a, b in group]}")
        length = lengths.pop()
        period = self.period if period is None else integer(period, "period", DatasetError)
        if period and length % period:
            raise DatasetError(f"samples: expected a whole number of periods of {period} samples, got "
                               f"{length} samples ({length / period:.6g} periods)")
        md = dict(self.metadata)
        md["samples"] = [[[a, b] for a, b in group] for group in parts] if per_experiment else \
            [[a, b] for a, b in parts[0]]

        def cut(x: np.ndarray) -> np.ndarray:
            return np.concatenate([x[e:e + 1, a:b] for e in range(x.shape[0]) for a, b in parts[e]])

        return dataclasses.replace(self, r=cut(self.r), u=cut(self.u), y=cut(self.y), metadata=md, period=period)

    def periods(self) -> Periods:
        """Read-only views ``(n_exp, n_periods, period, n)`` of ``r``, ``u`` and ``y``."""
        if not self.period:
            raise DatasetError("period: periods() needs a periodic dataset (period > 0), got period = 0")
        shape = (self.n_experiments, self.n_periods, self.period)
        return Periods(*(getattr(self, k).reshape(shape + (-1,)) for k in _SIGNALS))

    def replace(self, **changes) -> Dataset:
        """A new, re-validated dataset with ``changes`` applied (see :func:`dataclasses.replace`)."""
        unknown = sorted(set(changes) - {f.name for f in dataclasses.fields(self)})
        if unknown:
            raise DatasetError(f"replace: unknown field(s) {unknown}")
        return dataclasses.replace(self, **changes)


#: What an output measures, by the unit of its column (``metadata["units"]``, e.g. ``acc1 [m/s^2]``).
OUTPUT_KINDS = ("displacement", "velocity", "acceleration")
_LENGTH_UNITS = ("m", "mm", "um", "µm", "nm", "in", "rad", "mrad", "urad", "deg", "counts", "cts")


def _unit_kind(unit: str) -> str | None:
    u = unit.strip().replace(" ", "").replace("²", "^2").replace("**", "^").lower()
    if u in ("g", "mg"):
        return "acceleration"
    base, sep, per = u.partition("/")
    if base not in _LENGTH_UNITS:
        return None
    if not sep:
        return "displacement"
    per = per.replace("(", "").replace(")", "")
    if per in ("s", "sec"):
        return "velocity"
    if per in ("s^2", "s2", "s/s", "sec^2"):
        return "acceleration"
    return None


def output_kind(ds: Dataset) -> tuple[str | None, str]:
    """What the outputs of ``ds`` measure, from the units of their columns, and why.

    ``("acceleration", ...)`` when every output's unit is an acceleration (``m/s^2``, ``g``,
    ...), likewise ``"velocity"`` (``m/s``) and ``"displacement"`` (``m``, ``um``, ``rad``,
    ...); ``(None, reason)`` when the units are absent or differ.

    Examples
    --------
    >>> y = np.zeros((4, 2))
    >>> ds = Dataset.open_loop(100.0, y[:, :1], y, output_names=["a1", "a2"],
    ...                        metadata={"units": {"a1": "m/s^2", "a2": "g"}})
    >>> output_kind(ds)[0]
    'acceleration'
    """
    units = ds.metadata.get("units") if isinstance(ds.metadata, dict) else None
    units = units if isinstance(units, dict) else {}
    kinds = {name: _unit_kind(str(units[name])) if name in units else None for name in ds.output_names}
    found = set(kinds.values())
    if len(found) == 1 and None not in found:
        kind = found.pop()
        return kind, f"the outputs' units {sorted({str(units[n]) for n in ds.output_names})} are of {kind}"
    if not units:
        return None, "no units of the outputs in the data"
    return None, f"the outputs' units do not name one kind ({ {n: units.get(n) for n in ds.output_names} })"


# ---------------------------------------------------------------------------------------
# Files: NPZ, MATLAB .mat and CSV (one experiment)
# ---------------------------------------------------------------------------------------
_FORMATS = {".npz": "npz", ".mat": "mat", ".csv": "csv"}
_REQUIRED = ("schema", "fs", "period", "r", "u", "y")
_OPTIONAL = ("input_names", "output_names", "reference_names", "r_entry", "metadata")


def _format(path: Path) -> str:
    fmt = _FORMATS.get(path.suffix.lower())
    if fmt is None:
        raise DatasetError(f"path: expected a file ending in .npz, .mat or .csv, got {str(path)!r}")
    return fmt


def _fields(ds: Dataset) -> dict[str, Any]:
    out: dict[str, Any] = dict(
        schema=SCHEMA, fs=ds.fs, period=ds.period, r=ds.r, u=ds.u, y=ds.y,
        input_names=list(ds.input_names), output_names=list(ds.output_names),
        reference_names=list(ds.reference_names), metadata=ds.metadata,
    )
    if ds.r_entry is not None:
        out["r_entry"] = ds.r_entry
    return out


def save_dataset(path: str | os.PathLike, ds: Dataset) -> Path:
    """Write ``ds`` to ``path`` atomically; the suffix (.npz, .mat, .csv) picks the format.

    CSV holds one experiment only. Returns the path written. See ``docs/dataset.md``.
    """
    if not isinstance(ds, Dataset):
        raise DatasetError(f"ds: expected a Dataset, got {type(ds).__name__}")
    path = Path(path)
    fmt = _format(path)
    if fmt == "csv" and ds.n_experiments != 1:
        raise DatasetError(
            f"ds: a CSV file holds one experiment, got {ds.n_experiments}; save as .npz or .mat, "
            "or save ds.experiment(i)"
        )
    f = _fields(ds)

    def write(fh) -> None:
        if fmt == "npz":
            _files.write_npz(fh, f)
        elif fmt == "mat":
            _files.write_mat(fh, f)
        else:
            fh.write(_files.csv_text(ds).encode("utf-8"))

    return atomic_write(path, write)


def load_dataset(
    path: str | os.PathLike | Sequence[str | os.PathLike],
    *,
    fs: float | None = None,
    period: int | None = None,
    inputs: Sequence[str] | None = None,
    outputs: Sequence[str] | None = None,
    references: Sequence[str] | None = None,
    r_entry: REntry | None = None,
    open_loop: bool = False,
) -> Dataset:
    """Read a dataset from a .npz, .mat or .csv file, or from several (see ``docs/dataset.md``).

    The keyword arguments apply to CSV files only and take precedence over the CSV's
    ``# key: value`` header lines: ``fs`` (Hz), ``period`` (samples), the column names of
    ``inputs`` (``u``), ``outputs`` (``y``) and ``references`` (``r``), ``r_entry``, and
    ``open_loop=True`` for a file without excitation columns (then ``r = u``,
    ``r_entry="input"``; the header line ``# open_loop: true`` says the same). A CSV file with
    an ``experiment`` column holds one experiment per value of that column.

    Several files (a list of paths) are the experiments of one dataset, in the order given:
    they must agree on ``fs``, ``period``, the signal names and ``r_entry``; the keyword
    arguments apply to each. ``metadata`` is the first file's, with ``"files"`` listing them.

    Examples
    --------
    >>> import tempfile, pathlib
    >>> d = pathlib.Path(tempfile.mkdtemp())
    >>> t = np.arange(8) / 100.0
    >>> for e in (1, 2):
    ...     np.savetxt(d / f"run{e}.csv", np.c_[t, np.sin(e * t), np.cos(e * t)], delimiter=",",
    ...                header="t,force,pos", comments="")
    >>> ds = load_dataset([d / "run1.csv", d / "run2.csv"], inputs=["force"], outputs=["pos"],
    ...                   open_loop=True, period=4)
    >>> ds.n_experiments, ds.n_samples, ds.fs, ds.r_entry
    (2, 8, 100.0, 'input')

    Raises
    ------
    DatasetError
        If the file is missing, unreadable or not a ``workbench.dataset/1`` file, a field
        is missing or malformed, or the data fail :class:`Dataset` validation. The
        message starts with the name of the offending field.
    """
    if isinstance(path, (list, tuple)):
        if not path:
            raise DatasetError("path: expected one or more dataset files, got an empty list")
        kw_all = dict(fs=fs, period=period, inputs=inputs, outputs=outputs, references=references,
                      r_entry=r_entry, open_loop=open_loop)
        if len(path) == 1:
            return load_dataset(path[0], **kw_all)
        return _merge([load_dataset(p, **kw_all) for p in path], [str(p) for p in path])
    path = Path(path)
    fmt = _format(path)
    if not path.is_file():
        what = "a directory" if path.is_dir() else "not found"
        raise DatasetError(f"path: expected an existing file, got {str(path)!r} ({what})")
    csv_kw = dict(fs=fs, period=period, inputs=inputs, outputs=outputs, references=references,
                  r_entry=r_entry, open_loop=open_loop or None)
    if fmt == "csv":
        kw = _files.read_csv(path, **csv_kw)
        try:
            if kw.get("open_loop"):
                return Dataset.open_loop(**{k: v for k, v in kw.items() if k != "open_loop"})
            return Dataset(**kw)
        except DatasetError as exc:
            raise DatasetError(f"{exc} (in {str(path)!r})") from exc
    given = [k for k, v in csv_kw.items() if v is not None]
    if given:
        raise DatasetError(f"{given[0]}: keyword applies to CSV files only, got it for {str(path)!r}")
    raw = _files.read_npz(path) if fmt == "npz" else _files.read_mat(path)
    return _from_fields(raw, str(path))


def _from_fields(raw: dict[str, Any], src: str) -> Dataset:
    unknown = sorted(set(raw) - set(_REQUIRED) - set(_OPTIONAL))
    if "schema" not in raw:
        raise DatasetError(f"schema: expected {SCHEMA!r}, field missing in {src!r} (not a workbench dataset)")
    if raw["schema"] != SCHEMA:
        raise DatasetError(f"schema: expected {SCHEMA!r}, got {raw['schema']!r} in {src!r}")
    for k in _REQUIRED:
        if k not in raw:
            raise DatasetError(f"{k}: field missing in {src!r} (required by {SCHEMA})")
    if unknown:
        raise DatasetError(f"{unknown[0]}: unknown field in {src!r}; {SCHEMA} fields are {list(_REQUIRED + _OPTIONAL)}")
    md = raw.get("metadata", "{}")
    try:
        metadata = json.loads(md) if isinstance(md, str) else md
    except ValueError as exc:
        raise DatasetError(f"metadata: expected a JSON object string, got {md!r} in {src!r}") from exc
    kw = {k: raw[k] for k in ("fs", "period", "r", "u", "y") + _OPTIONAL[:4] if k in raw}
    try:
        return Dataset(**kw, metadata=metadata)
    except DatasetError as exc:
        raise DatasetError(f"{exc} (in {src!r})") from exc


def _merge(parts: list[Dataset], sources: list[str]) -> Dataset:
    """The experiments of several datasets as one (they must agree on rate, period and names)."""
    first = parts[0]
    for src, ds in zip(sources[1:], parts[1:]):
        checks = (("fs", first.fs, ds.fs), ("period", first.period, ds.period),
                  ("input_names", first.input_names, ds.input_names),
                  ("output_names", first.output_names, ds.output_names),
                  ("reference_names", first.reference_names, ds.reference_names),
                  ("r_entry", first.r_entry, ds.r_entry), ("n_samples", first.n_samples, ds.n_samples))
        for name, want, got in checks:
            same = np.isclose(want, got, rtol=1e-9) if name == "fs" else want == got
            if not same:
                raise DatasetError(f"{name}: expected the same in every file ({want!r} in {sources[0]!r}), "
                                   f"got {got!r} in {src!r}")
    md = dict(first.metadata)
    md["files"] = sources
    return dataclasses.replace(first, r=np.concatenate([d.r for d in parts]), u=np.concatenate([d.u for d in parts]),
                               y=np.concatenate([d.y for d in parts]), metadata=md)
