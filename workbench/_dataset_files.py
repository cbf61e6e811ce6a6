"""Readers and writers of the ``workbench.dataset/1`` file formats (NPZ, MAT, CSV).

Private helpers of :mod:`workbench.data`: readers return plain field dictionaries, and
:func:`workbench.data.load_dataset` builds and validates the :class:`~workbench.data.Dataset`.
"""

from __future__ import annotations

import csv
import io
import json
import re
from pathlib import Path
from typing import Any

import numpy as np

from .errors import DatasetError
from .io import load_npz, to_json
from .io import write_npz as write_npz_file

SCHEMA = "workbench.dataset/1"
SIGNALS = ("r", "u", "y")
NAME_FIELDS = {"r": "reference_names", "u": "input_names", "y": "output_names"}
_CSV_KEYS = ("schema", "fs", "period", "r_entry", "references", "inputs", "outputs", "metadata", "open_loop",
             "experiment")
#: The column that numbers the experiments of a CSV file holding several (any values; rows of
#: one experiment together), unless a ``# experiment: NAME`` header line names another.
EXPERIMENT_COLUMN = "experiment"
_CSV_ROLES = {"references": "r", "inputs": "u", "outputs": "y"}


#: Dataset NPZ archives are stored uncompressed, in float64. Measured on the demo's dataset
#: (6 experiments x 70,000 samples x 6 channels for each of r, u, y): 60.5 MB stored, 58.1 MB
#: deflated (4 % smaller: the noise in the last bits of every sample does not compress), written
#: in 0.06 s stored against 2.9 s deflated, read in 0.08 s against 0.7 s (docs/dataset.md).
NPZ_COMPRESSED = False


def write_npz(fh, fields: dict[str, Any]) -> None:
    """Write ``fields`` (strings and name lists as unicode arrays) as an NPZ archive.

    ``fields["schema"]`` and ``fields["metadata"]`` (a dict) become the container's schema tag
    and JSON metadata entry (:func:`workbench.io.write_npz`). Stored uncompressed and at full
    precision (:data:`NPZ_COMPRESSED`): deflate saves about 4 % on measured signals at about
    50 times the writing time.
    """
    arrays = {k: np.asarray(v, dtype=str) if isinstance(v, (str, list)) else np.asarray(v)
              for k, v in fields.items() if k not in ("schema", "metadata")}
    write_npz_file(fh, arrays, schema=fields["schema"], metadata=fields.get("metadata"),
                   compressed=NPZ_COMPRESSED, error=DatasetError)


def write_mat(fh, fields: dict[str, Any]) -> None:
    """Write ``fields`` as a MATLAB v5 file (name lists as cell arrays of char, metadata as JSON text)."""
    import scipy.io

    mat = {k: np.array(v, dtype=object) if isinstance(v, list) else v for k, v in fields.items()}
    if isinstance(mat.get("metadata"), dict):
        mat["metadata"] = to_json(mat["metadata"], error=DatasetError)
    scipy.io.savemat(fh, mat, do_compression=True)


# -- NPZ -----------------------------------------------------------------------------------
def read_npz(path: Path) -> dict[str, Any]:
    """Dataset fields of an NPZ file (schema checked, metadata parsed, scalars unpacked)."""
    content = load_npz(path, schema=SCHEMA, error=DatasetError, what="dataset")
    raw: dict[str, Any] = {"schema": SCHEMA, "metadata": content.metadata}
    for k, a in content.arrays.items():
        if k == "r_entry":
            raw[k] = str(a.item()) if a.size == 1 else a.tolist()
        elif k in ("fs", "period"):
            raw[k] = _scalar(a, k, path)
        elif k in NAME_FIELDS.values():
            raw[k] = [str(v) for v in np.atleast_1d(a).tolist()]
        else:
            raw[k] = a
    return raw


def _scalar(a: np.ndarray, name: str, path: Path) -> Any:
    if a.size != 1:
        raise DatasetError(f"{name}: expected a scalar, got an array of shape {a.shape} in {str(path)!r}")
    return a.reshape(()).item()


# -- MAT -----------------------------------------------------------------------------------
def _mat_text(a: Any) -> list[str]:
    """Strings of a MATLAB char array (one per row) or cell array of char arrays."""
    if isinstance(a, str):
        return [a]
    a = np.asarray(a)
    if a.dtype == object:
        return [s for v in a.ravel() for s in _mat_text(v)]
    if a.dtype.kind == "U":
        return [str(s).rstrip() for s in a.ravel()]
    return [str(v) for v in a.ravel().tolist()]


def read_mat(path: Path) -> dict[str, Any]:
    import scipy.io

    try:
        mat = scipy.io.loadmat(path, squeeze_me=False, chars_as_strings=True)
    except NotImplementedError as exc:  # MATLAB v7.3 (HDF5)
        raise DatasetError(
            f"path: cannot read {str(path)!r}: MATLAB v7.3 files are not supported, save with -v7 ({exc})"
        ) from exc
    except Exception as exc:
        raise DatasetError(f"path: cannot read {str(path)!r} as a MATLAB .mat dataset ({exc})") from exc
    raw: dict[str, Any] = {}
    for k, a in mat.items():
        if k.startswith("__"):
            continue
        if k in ("schema", "r_entry", "metadata"):
            txt = _mat_text(a)
            raw[k] = txt[0] if len(txt) == 1 else "".join(txt) if k == "metadata" else txt
        elif k in ("fs", "period"):
            raw[k] = _scalar(np.asarray(a), k, path)
        elif k in NAME_FIELDS.values():
            raw[k] = _mat_text(a)
        else:
            raw[k] = a
    _unsqueeze_mat(raw)
    return raw


def _unsqueeze_mat(raw: dict[str, Any]) -> None:
    """Undo MATLAB's dropping of a trailing singleton dimension and row-vector signals.

    A 2-D signal ``(a, b)`` may be ``(n_samples, n)`` of one experiment (the default),
    ``(n_exp, n_samples)`` of a single signal (trailing 1 dropped), or a row vector
    ``(n, n_samples)``; the signal's names and the other signals' shapes decide.
    """
    ref = next((raw[k].shape[:2] for k in SIGNALS if isinstance(raw.get(k), np.ndarray) and raw[k].ndim == 3), None)
    for k in SIGNALS:
        a = raw.get(k)
        if not isinstance(a, np.ndarray) or a.ndim != 2 or a.dtype == object:
            continue
        n_ch = len(raw[NAME_FIELDS[k]]) if NAME_FIELDS[k] in raw else None
        if n_ch is None and ref is None:
            raw[k] = a.T[None] if a.shape[0] == 1 < a.shape[1] else a[None]
        else:
            cands = [a[None], a[:, :, None], a.T[None]]
            good = [c for c in cands if (n_ch is None or c.shape[2] == n_ch) and (ref is None or c.shape[:2] == ref)]
            raw[k] = good[0] if good else a[None]
        ref = ref or raw[k].shape[:2]


# -- CSV -----------------------------------------------------------------------------------
def _is_open_loop(ds) -> bool:
    """Whether ``ds`` is in the open-loop form of :meth:`Dataset.open_loop` (``r = u`` at the input,
    ``metadata["loop"] == "open"``, which that form sets again on reading: a dataset that only looks
    like it keeps its reference columns, so that it reads back as it was)."""
    return (ds.r_entry == "input" and ds.r.shape == ds.u.shape and tuple(ds.reference_names) == tuple(ds.input_names)
            and bool(np.array_equal(ds.r, ds.u)) and (ds.metadata or {}).get("loop") == "open")


def csv_text(ds) -> str:
    """The CSV text of a one-experiment dataset (open-loop data without the copy of ``u`` as ``r``)."""
    open_loop = _is_open_loop(ds)
    head = {"schema": SCHEMA, "fs": ds.fs, "period": ds.period, "r_entry": ds.r_entry,
            "references": list(ds.reference_names), "inputs": list(ds.input_names),
            "outputs": list(ds.output_names), "metadata": ds.metadata}
    if open_loop:
        head = {k: v for k, v in head.items() if k not in ("r_entry", "references")}
        head["open_loop"] = True
    lines = [f"# {k}: {json.dumps(v)}" for k, v in head.items() if v is not None]
    refs = () if open_loop else tuple(ds.reference_names)
    signals = list(refs + ds.input_names + ds.output_names)
    cols = signals if "t" in signals else ["t"] + signals
    buf = io.StringIO()
    quoting = csv.QUOTE_ALL if cols[0].startswith("#") else csv.QUOTE_MINIMAL  # not a comment line
    csv.writer(buf, lineterminator="\n", quoting=quoting).writerow(cols)
    data = np.concatenate(([] if open_loop else [ds.r[0]]) + [ds.u[0], ds.y[0]], axis=1)
    if "t" not in signals:
        data = np.concatenate([ds.t[:, None], data], axis=1)
    np.savetxt(buf, data, fmt="%.17g", delimiter=",")
    return "\n".join(lines) + "\n" + buf.getvalue()


def _csv_value(key: str, text: str) -> Any:
    try:
        value = json.loads(text)
    except ValueError:
        value = text
    if key in _CSV_ROLES and isinstance(value, str):
        value = [v.strip() for v in value.split(",") if v.strip()]
    return value


def read_csv(path: Path, **kw: Any) -> dict[str, Any]:
    """Dataset keyword arguments from a CSV file (``open_loop=True`` means use ``Dataset.open_loop``)."""
    src = str(path)
    try:
        text = path.read_text(encoding="utf-8-sig")
    except (OSError, UnicodeDecodeError) as exc:
        raise DatasetError(f"path: cannot read {src!r} as a CSV dataset ({exc})") from exc
    lines = text.splitlines()
    head: dict[str, Any] = {}
    i = 0
    while i < len(lines) and (lines[i].lstrip().startswith("#") or not lines[i].strip()):
        body = lines[i].lstrip()[1:].strip()
        key, sep, value = body.partition(":")
        key = key.strip()
        if sep and key.isidentifier():
            if key not in _CSV_KEYS:
                raise DatasetError(
                    f"{key}: unknown CSV header key in {src!r} (line {i + 1}); known keys are {list(_CSV_KEYS)}"
                )
            head[key] = _csv_value(key, value.strip())
        i += 1
    if i == len(lines):
        raise DatasetError(f"path: expected a header row of column names in {src!r}, found none")
    if "schema" in head and head["schema"] != SCHEMA:
        raise DatasetError(f"schema: expected {SCHEMA!r}, got {head['schema']!r} in {src!r}")
    header_row = i + 1
    sep = csv_separator(lines[i])
    columns = [c.strip() for c in next(csv.reader([lines[i]], delimiter=sep))]
    opt = {k: (kw[k] if kw.get(k) is not None else head.get(k)) for k in ("fs", "period", "r_entry", "metadata")}
    roles = {}
    for key in _CSV_ROLES:
        v = kw[key] if kw.get(key) is not None else head.get(key)
        roles[key] = None if v is None else ([v] if isinstance(v, str) else [str(c) for c in v])
    named = [c for c in columns if c]
    for key in ("inputs", "outputs"):
        if not roles[key]:
            raise DatasetError(
                f"{key}: expected the {key[:-1]} column names, got none for {src!r}; pass "
                f"load_dataset(path, {key}=[...]) (workbench: --{key} NAME,...) or add a '# {key}: [...]' "
                f"header line (columns: {named})"
            )
    head_ol = head.get("open_loop", False)
    if not isinstance(head_ol, bool):
        raise DatasetError(f"open_loop: expected true or false in the header of {src!r}, got {head_ol!r}")
    open_loop = bool(kw.get("open_loop")) or head_ol
    if open_loop:
        if roles["references"]:
            raise DatasetError(
                f"open_loop: expected no reference columns with open_loop=True, got {roles['references']}"
            )
        if opt["r_entry"] not in (None, "input"):
            raise DatasetError(f"r_entry: open-loop data has r_entry='input', got {opt['r_entry']!r}")
    elif not roles["references"]:
        raise DatasetError(
            f"references: expected the excitation (r) column names, got none for {src!r}; pass "
            "references=[...] (workbench: --references NAME,...) or a '# references: [...]' header line; for "
            "open-loop data (no separate excitation, r = u) pass open_loop=True (workbench: --open-loop) or add "
            "a '# open_loop: true' header line"
        )
    rows = [(n + 1, row) for n, row in enumerate(csv.reader(lines[i + 1:], delimiter=sep), start=i + 1)
            if row and any(c.strip() for c in row)]
    if not rows:
        raise DatasetError(f"path: expected data rows after the header row (line {header_row}) of {src!r}, found none")
    n_min = max(j for j, c in enumerate(columns) if c) + 1  # empty trailing names may have no cells
    for line_no, row in rows:
        if not n_min <= len(row) <= len(columns):
            raise DatasetError(
                f"path: expected {len(columns)} values per row in {src!r} (as the header row, line {header_row}), "
                f"got {len(row)} on line {line_no}"
            )
    # the experiment column (several experiments in one file)
    exp_name = head.get(EXPERIMENT_COLUMN)
    if exp_name is not None and not (isinstance(exp_name, str) and exp_name in columns):
        raise DatasetError(f"experiment: column {exp_name!r} (from the header) not found in {src!r}; "
                           f"columns are {named}")
    exp_name = exp_name or EXPERIMENT_COLUMN
    signals = [c for key in _CSV_ROLES for c in (roles[key] or [])]
    exp_col = columns.index(exp_name) if columns.count(exp_name) == 1 and exp_name not in signals else None
    # columns per role: by position if the header lists them all in file order, else by name
    index = [j for j, c in enumerate(columns) if j != exp_col and c]
    body = [columns[j] for j in index]
    t_col = index[0] if body and _is_time(body[0]) and body[0] not in signals else None
    rest = body[1:] if t_col is not None else body
    pick: dict[str, list[int]] = {}
    if rest == signals:
        start = 1 if t_col is not None else 0
        for key in _CSV_ROLES:
            n = len(roles[key] or [])
            pick[key] = index[start:start + n]
            start += n
    else:
        found = {(key, c): _find_column(columns, c) for key in _CSV_ROLES for c in (roles[key] or [])}
        missing = [(key, c) for (key, c), j in found.items() if j is None]
        if missing:
            key, c = missing[0]
            names = [name for _, name in missing]
            raise DatasetError(f"{key}: column {c!r} not found in {src!r}; columns are {named}"
                               + (f" (missing: {names})" if len(names) > 1 else ""))
        for key in _CSV_ROLES:
            if roles[key]:
                pick[key] = [_column(columns, c, key, src) for c in roles[key]]
        used = {j for js in pick.values() for j in js}
        t_col = next((j for j in index if _is_time(columns[j]) and j not in used), None)
    used = {j for js in pick.values() for j in js}
    fs_col = next((j for j in index if split_unit(columns[j])[0].lower() == "fs" and j not in used and j != t_col),
                  None)
    data = {j: _parse_column(rows, j, columns[j], src, sep) for j in sorted(used | {t_col, exp_col} - {None})}
    n_rows = len(rows)
    groups = _experiments(data[exp_col], src, exp_name) if exp_col is not None else [np.arange(n_rows)]
    fs = opt["fs"]
    if fs_col is not None:
        fs = _fs_column(rows, fs_col, columns[fs_col], src, sep, fs)
    t = None if t_col is None else data[t_col] * _time_scale(columns[t_col])
    for g in groups:
        fs = _csv_fs(fs, None if t is None else t[g], src)
    period = 0 if opt["period"] is None else opt["period"]
    md = dict(opt["metadata"]) if isinstance(opt["metadata"], dict) else ({} if opt["metadata"] is None
                                                                            else opt["metadata"])
    units = {split_unit(columns[j])[0]: split_unit(columns[j])[1] for j in used if split_unit(columns[j])[1]}
    if units and isinstance(md, dict):
        md.setdefault("units", units)

    def stack(key: str) -> np.ndarray:
        return np.stack([np.column_stack([data[j][g] for j in pick[key]]) for g in groups])

    def names(key: str) -> list[str]:
        return [_signal_name(columns[j], given) for j, given in zip(pick[key], roles[key])]

    common = dict(fs=fs, period=period, input_names=names("inputs"), output_names=names("outputs"), metadata=md)
    if open_loop:
        return dict(common, u=stack("inputs"), y=stack("outputs"), open_loop=True)
    return dict(common, r=stack("references"), u=stack("inputs"), y=stack("outputs"),
                reference_names=names("references"), r_entry=opt["r_entry"])


#: A column name with a unit suffix: ``acc1 [m/s^2]``, ``force (N)``.
_UNIT = re.compile(r"^(?P<name>.*?)\s*(?:\[(?P<bracket>[^\]]*)\]|\((?P<paren>[^)]*)\))\s*$")
#: Separators a CSV file may use (the header row decides: the one it holds most often).
CSV_SEPARATORS = (",", ";", "\t")
#: Names of the time column (with an optional unit ``s`` or ``ms``) and of a sample-rate column.
_TIME_NAMES = ("t", "time")
_TIME_UNITS = {None: 1.0, "s": 1.0, "sec": 1.0, "ms": 1e-3}


def csv_separator(header: str) -> str:
    """The separator of a CSV file: the one of :data:`CSV_SEPARATORS` its header row holds most often.

    Examples
    --------
    >>> csv_separator("t;force [N];acc1 [m/s^2];"), csv_separator("t,u,y")
    (';', ',')
    """
    counts = [header.count(s) for s in CSV_SEPARATORS]
    return CSV_SEPARATORS[int(np.argmax(counts))] if max(counts) > 0 else ","


def split_unit(column: str) -> tuple[str, str | None]:
    """A column name and its unit suffix, if any.

    Examples
    --------
    >>> split_unit("acc1 [m/s^2]"), split_unit("force (N)"), split_unit("x")
    (('acc1', 'm/s^2'), ('force', 'N'), ('x', None))
    """
    m = _UNIT.match(column)
    if m is None or not m.group("name"):
        return column, None
    unit = (m.group("bracket") if m.group("bracket") is not None else m.group("paren")).strip()
    return m.group("name").strip(), unit or None


def _is_time(column: str) -> bool:
    name, unit = split_unit(column)
    return name.lower() in _TIME_NAMES and unit in _TIME_UNITS


def _time_scale(column: str) -> float:
    return _TIME_UNITS[split_unit(column)[1]]


def _find_column(columns: list[str], name: str) -> int | None:
    """The index of column ``name``: the name as written, else the name without its unit (if unique)."""
    if name in columns:
        return columns.index(name)
    base = [j for j, c in enumerate(columns) if c and split_unit(c)[0] == split_unit(name)[0]]
    return base[0] if len(base) == 1 else None


def _signal_name(column: str, given: str) -> str:
    """The signal name of a column: its name without the unit suffix."""
    return split_unit(column)[0] or given


def _cell_floats(cells: list[str], sep: str) -> np.ndarray:
    if sep == ";":  # a decimal comma goes with the semicolon
        cells = [c.replace(",", ".") for c in cells]
    return np.array(cells, dtype=float)


def _parse_column(rows: list, j: int, name: str, src: str, sep: str) -> np.ndarray:
    """The numbers of column ``j`` (only the columns a dataset uses are parsed)."""
    cells = [row[j].strip() if j < len(row) else "" for _, row in rows]
    try:
        return _cell_floats(cells, sep)
    except ValueError:
        bad = next(k for k, c in enumerate(cells) if not _is_float(c.replace(",", ".") if sep == ";" else c))
        raise DatasetError(
            f"{name}: expected a number, got {cells[bad]!r} on line {rows[bad][0]} of {src!r}"
        ) from None


def _fs_column(rows: list, j: int, name: str, src: str, sep: str, fs: Any) -> Any:
    """The sample rate of an ``fs`` column: its non-empty cells, which must all agree (and with ``fs``)."""
    cells = [(line, row[j].strip()) for line, row in rows if j < len(row) and row[j].strip()]
    if not cells:
        return fs
    values = _parse_column([(line, [c]) for line, c in cells], 0, name, src, sep)
    differ = np.flatnonzero(values != values[0])
    if differ.size:
        k = int(differ[0])
        raise DatasetError(f"{name}: expected one sample rate in the column, got {values[0]:g} on line "
                           f"{cells[0][0]} and {values[k]:g} on line {cells[k][0]} of {src!r}")
    if fs is not None:
        try:
            agree = np.isclose(float(fs), values[0], rtol=1e-9)
        except (TypeError, ValueError):
            agree = True  # Dataset reports the bad value
        if not agree:
            raise DatasetError(f"{name}: expected the sample rate given ({fs:g} Hz), got {values[0]:g} on line "
                               f"{cells[0][0]} of {src!r}")
        return fs
    return float(values[0])


def _experiments(values: np.ndarray, src: str, name: str) -> list[np.ndarray]:
    """Row indices of each experiment (in order of first appearance); all of the same length."""
    keys, first, inverse = np.unique(values, return_index=True, return_inverse=True)
    order = np.argsort(first)
    groups = [np.flatnonzero(inverse == k) for k in order]
    sizes = {int(keys[k]) if float(keys[k]).is_integer() else float(keys[k]): g.size for k, g in zip(order, groups)}
    if len(set(sizes.values())) != 1:
        raise DatasetError(f"{name}: expected the same number of rows in every experiment of {src!r}, got {sizes}")
    for g in groups:
        if np.any(np.diff(g) != 1):
            raise DatasetError(f"{name}: expected the rows of each experiment together in {src!r}, got "
                               f"experiment {values[g[0]]:g} interleaved with others")
    return groups


def _is_float(text: str) -> bool:
    try:
        float(text)
    except ValueError:
        return False
    return True


def _column(columns: list[str], name: str, key: str, src: str) -> int:
    """The index of column ``name`` (as written, else without its unit suffix); it must occur once."""
    count = columns.count(name)
    if count == 0:
        count = sum(1 for c in columns if c and split_unit(c)[0] == split_unit(name)[0])
    if count != 1:
        what = "not found" if count == 0 else f"found {count} times"
        raise DatasetError(f"{key}: column {name!r} {what} in {src!r}; columns are {[c for c in columns if c]}")
    return _find_column(columns, name)


def _csv_fs(fs: Any, t: np.ndarray | None, src: str) -> float:
    """The sampling frequency from ``fs`` and/or the ``t`` column (checked against each other)."""
    if t is None:
        if fs is None:
            raise DatasetError(
                f"fs: expected a sampling frequency in Hz, got none for {src!r}; pass load_dataset(path, fs=...), "
                "add a '# fs: ...' header line or a 't' column"
            )
        return fs
    if t.size < 2:
        return fs
    dt = np.diff(t)
    mean_dt = (t[-1] - t[0]) / (t.size - 1)
    if not (mean_dt > 0 and np.all(np.abs(dt - mean_dt) <= 0.1 * mean_dt)):
        raise DatasetError(
            f"t: expected uniformly spaced, increasing sample times in {src!r}, got spacings from "
            f"{dt.min():.6g} to {dt.max():.6g} s"
        )
    if fs is None:
        return 1.0 / mean_dt
    try:
        fs_f = float(fs)
    except (TypeError, ValueError):
        return fs  # Dataset reports the bad value
    if fs_f > 0 and abs(mean_dt * fs_f - 1.0) > 1e-4:
        raise DatasetError(f"t: expected a sample spacing of 1/fs = {1 / fs_f:.6g} s, got {mean_dt:.6g} s in {src!r}")
    return fs
