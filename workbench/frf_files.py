"""FRF files: the ``workbench.frf/1`` NPZ format, MATLAB arrays, complex CSV and UFF 58.

A measured frequency response arrives from servo software or a dynamic signal analyser more
often than a time record. :func:`load_frf` reads it into the workbench's :class:`~workbench.frf.FRF`
(the object every command takes) and :func:`save_frf` writes one; the format follows the
file's suffix:

``.npz`` -- ``workbench.frf/1``
    Every field of the FRF: ``f_hz`` ``(n_freq,)``, the complex response ``G``
    ``(n_freq, n_out, n_in)``, its element variance ``var`` (NaN: unknown), the optional
    covariance of ``vec(G)``, the period means and the joint noise covariance the SML fit and
    the gap workflow use (``Y_lines``, ``U_lines``, ``noise_cov``, ``noise_dof``), the noise
    and nonlinear variances of a best linear approximation, the sample rate ``fs`` (0 for a
    continuous-time response), channel names, units and the method in the metadata. A file
    written here reads back identically.
``.mat`` -- plain MATLAB arrays, as an ``frd`` / ``idfrd`` object's fields
    ``Frequency`` ``(n_freq,)``, ``ResponseData`` ``(n_out, n_in, n_freq)``, ``Ts`` (0 or
    absent: continuous; ``-1``: unspecified), ``FrequencyUnit`` (``'rad/s'`` by default, as
    MATLAB's, or ``'Hz'``), ``InputName`` / ``OutputName`` (cell arrays of char) and
    optionally ``CovarianceData`` ``(n_out, n_in, 2, 2, n_freq)`` (real and imaginary parts, as
    ``idfrd``'s) or ``Variance`` ``(n_out, n_in, n_freq)``. In MATLAB:
    ``s = struct(get(sys)); save('frf.mat', '-struct', 's')`` (or a struct variable holding
    them). Names are matched without case, ``w`` / ``f_hz`` / ``response`` are accepted too.
``.csv`` -- complex CSV, one row per frequency
    A ``frequency_hz`` (or ``frequency_rad_s``) column, then per element ``OUT/IN:re`` and
    ``OUT/IN:im``, or ``OUT/IN:mag`` (linear) and ``OUT/IN:phase_deg``, and optionally
    ``OUT/IN:var``. ``# key: value`` lines before the header carry ``fs``, ``units`` and
    ``method`` (the same header convention as dataset CSV files).
``.uff`` / ``.unv`` -- universal file, dataset 58
    One function (type 4, frequency response function) per element, ``rsp_node`` /
    ``ref_node`` the output / input numbers, read and written through pyuff. Dataset 58 has no
    sample rate: the writer puts ``fs=...`` in ``id4`` and the reader takes it from there (or
    from ``fs=``); otherwise the response is continuous-time. The format writes an uneven
    abscissa with six significant digits (``E13.5``), so frequencies read back to 1e-6
    relative (the response to 1e-11); the other formats read back exactly.

Every reader refuses a malformed file with a :class:`~workbench.errors.DatasetError` naming the
field, the file, what was expected and what was found.
"""

from __future__ import annotations

import csv
import io
import os
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from .errors import DatasetError
from .frf import FRF
from .io import atomic_write, load_npz, save_npz

__all__ = ["FRF_SCHEMA", "FRF_FORMATS", "make_frf", "save_frf", "load_frf", "has_variance", "is_frf_file"]

FRF_SCHEMA = "workbench.frf/1"
#: File suffix -> format name.
FRF_FORMATS = {".npz": "npz", ".mat": "mat", ".csv": "csv", ".uff": "uff", ".unv": "uff"}

#: Optional array fields of the NPZ file (saved when present).
_OPTIONAL_ARRAYS = ("cov", "Y_lines", "U_lines", "noise_cov", "u_snr", "var_noise", "var_nonlinear")
_LINE_ARRAYS = ("lines", "detection_lines", "detection_level", "detection_floor", "even_lines", "even_level",
                "even_floor", "noise_y")
_SCALARS = ("fs", "period", "n_periods", "n_transient", "noise_dof")


def _names(names, n: int, prefix: str, field: str, src: str) -> tuple[str, ...]:
    if names is None:
        return tuple(f"{prefix}{i + 1}" for i in range(n))
    out = tuple(str(x).strip() for x in names)
    if len(out) != n or any(not x for x in out):
        raise DatasetError(f"{field}: expected {n} non-empty names in {src}, got {list(out)}")
    return out


def make_frf(f_hz, G, *, var=None, fs: float = 0.0, input_names: Sequence[str] | None = None,
             output_names: Sequence[str] | None = None, method: str = "imported", units: str = "stage units",
             cov=None, notes: Sequence[str] = (), source: str = "arguments") -> FRF:
    """An :class:`~workbench.frf.FRF` from a response alone (an analyser's or a file's).

    Parameters
    ----------
    f_hz : array_like, shape (n_freq,)
        Frequencies in Hz, increasing, > 0.
    G : array_like, shape (n_freq, n_out, n_in)
        Complex response (a 1-D array is one SISO element).
    var : array_like, shape (n_freq, n_out, n_in), optional
        ``E|G_est - G|^2`` per element; default unknown (NaN: a fit on it has no sigmas).
    fs : float
        Sample rate in Hz of a sampled response; 0 for a continuous-time one.
    input_names, output_names : sequence of str, optional
    method, units : str
    cov : array_like, shape (n_freq, n_out n_in, n_out n_in), optional
        Covariance of ``vec(G)`` (row-major).
    notes : sequence of str
    source : str
        What to name in error messages (the file).

    Returns
    -------
    FRF
        With empty detection-line fields (no time record behind it).

    Examples
    --------
    >>> frf = make_frf([1.0, 2.0], [0.5, 0.25j], fs=1000.0)
    >>> frf.G.shape, frf.input_names, bool(np.isnan(frf.var).all())
    ((2, 1, 1), ('u1',), True)
    """
    f = np.asarray(f_hz, float).reshape(-1) if np.ndim(f_hz) <= 1 else np.asarray(f_hz, float)
    if f.ndim != 1 or f.size == 0 or not np.all(np.isfinite(f)):
        raise DatasetError(f"frequency: expected a 1-D array of finite frequencies in {source}, got shape "
                           f"{np.shape(f_hz)}")
    if np.any(f <= 0) or np.any(np.diff(f) <= 0):
        raise DatasetError(f"frequency: expected increasing frequencies > 0 Hz in {source}, got "
                           f"{f[:3].tolist()}...{f[-2:].tolist()}")
    H = np.asarray(G)
    if H.ndim == 1:
        H = H[:, None, None]
    if H.ndim != 3 or H.shape[0] != f.size:
        raise DatasetError(f"response: expected shape (n_freq, n_out, n_in) with n_freq = {f.size} in {source}, "
                           f"got {H.shape}")
    H = H.astype(complex)
    if not np.all(np.isfinite(H)):
        raise DatasetError(f"response: expected finite values in {source}, got {int(np.sum(~np.isfinite(H)))} "
                           "non-finite")
    if var is None:
        v = np.full(H.shape, np.nan)
    else:
        v = np.asarray(var, float)
        if v.ndim == 1 and H.shape[1:] == (1, 1):
            v = v[:, None, None]
        if v.shape != H.shape:
            raise DatasetError(f"variance: expected shape {H.shape} (as the response) in {source}, got {v.shape}")
        if np.any(v < 0):
            raise DatasetError(f"variance: expected values >= 0 in {source}, got a minimum of {np.nanmin(v):g}")
    try:
        rate = float(fs or 0.0)
    except (TypeError, ValueError) as exc:
        raise DatasetError(f"fs: expected a sample rate >= 0 Hz (0: continuous) in {source}, got {fs!r}") from exc
    if not (np.isfinite(rate) and rate >= 0):
        raise DatasetError(f"fs: expected a sample rate >= 0 Hz (0: continuous) in {source}, got {fs!r}")
    if rate and f[-1] >= rate / 2 * (1 + 1e-9):
        raise DatasetError(f"frequency: expected frequencies below the Nyquist frequency {rate / 2:g} Hz of fs = "
                           f"{rate:g} Hz in {source}, got up to {f[-1]:g} Hz")
    l, m = H.shape[1:]
    if cov is not None:
        cov = np.asarray(cov, complex)
        if cov.shape != (f.size, l * m, l * m):
            raise DatasetError(f"cov: expected shape {(f.size, l * m, l * m)} in {source}, got {cov.shape}")
    empty = np.zeros((0,), int)
    return FRF(f_hz=f, G=H, var=v, lines=empty, detection_lines=empty, detection_level=np.zeros((0, l)),
               detection_floor=np.zeros((0, l)), even_lines=empty, even_level=np.zeros((0, l)),
               even_floor=np.zeros((0, l)), noise_y=np.full((f.size, l), np.nan), n_periods=1, n_transient=0,
               fs=rate, period=0, input_names=_names(input_names, m, "u", "input_names", source),
               output_names=_names(output_names, l, "y", "output_names", source), cov=cov, method=str(method),
               units=str(units), notes=tuple(notes))


def has_variance(frf) -> bool:
    """Whether ``frf.var`` is known (finite) at every line and element."""
    return bool(np.all(np.isfinite(np.asarray(frf.var, float))))


def _format(path: Path) -> str:
    fmt = FRF_FORMATS.get(path.suffix.lower())
    if fmt is None:
        raise DatasetError(f"path: expected an FRF file ending in {sorted(FRF_FORMATS)}, got {str(path)!r}")
    return fmt


def is_frf_file(path: str | os.PathLike) -> bool:
    """Whether ``path`` holds an FRF rather than a dataset (the commands that take either ask).

    ``.uff`` / ``.unv``: always; ``.npz``: its ``schema`` is ``workbench.frf/1``; ``.mat``: it has a
    ``ResponseData`` (or ``response``) variable; ``.csv``: its header names a ``frequency_hz`` or
    ``frequency_rad_s`` column. Missing or unreadable files: False (the dataset reader explains).
    """
    path = Path(path)
    fmt = FRF_FORMATS.get(path.suffix.lower())
    if fmt is None or not path.is_file():
        return False
    if fmt == "uff":
        return True
    try:
        if fmt == "npz":
            with np.load(path, allow_pickle=False) as npz:
                return "schema" in npz.files and str(npz["schema"]) == FRF_SCHEMA
        if fmt == "mat":
            import scipy.io

            names = {n.lower() for n, _, _ in scipy.io.whosmat(path)}
            if names & {"responsedata", "response"}:
                return True
            structs = [n for n, _, cls in scipy.io.whosmat(path) if cls == "struct"]
            if len(structs) == 1:
                raw = scipy.io.loadmat(path, variable_names=structs)[structs[0]].reshape(-1)[0]
                return bool({n.lower() for n in raw.dtype.names} & {"responsedata", "response"})
            return False
        with open(path, encoding="utf-8-sig") as fh:
            for line in fh:
                if line.startswith("#") or not line.strip():
                    continue
                cols = {c.strip().lower() for c in line.split(",")}
                return bool(cols & {"frequency_hz", "frequency_rad_s"})
    except (OSError, ValueError, KeyError, UnicodeDecodeError, NotImplementedError, TypeError):
        return False
    return False


# -- writing ---------------------------------------------------------------------------------
def save_frf(path: str | os.PathLike, frf: FRF, *, metadata: dict | None = None) -> Path:
    """Write ``frf`` to ``path`` (format from the suffix, see the module docstring), atomically.

    ``.npz`` keeps every field; ``.mat``, ``.csv`` and ``.uff`` keep the frequencies, the
    response, the variance (not in UFF), the sample rate, the names, units and method.
    """
    path = Path(path)
    fmt = _format(path)
    if fmt == "npz":
        return _save_npz(path, frf, metadata)
    if fmt == "mat":
        return _save_mat(path, frf)
    if fmt == "csv":
        return atomic_write(path, lambda fh: fh.write(_csv_text(frf).encode("utf-8")))
    return _save_uff(path, frf)


def _save_npz(path: Path, frf: FRF, metadata) -> Path:
    arrays: dict[str, Any] = {"f_hz": frf.f_hz, "G": frf.G, "var": frf.var,
                              "input_names": np.array(list(frf.input_names)),
                              "output_names": np.array(list(frf.output_names))}
    for k in _OPTIONAL_ARRAYS + _LINE_ARRAYS:
        v = getattr(frf, k)
        if v is not None:
            arrays[k] = np.asarray(v)
    for k in _SCALARS:
        arrays[k] = np.array(getattr(frf, k))
    meta = {"method": frf.method, "units": frf.units, "notes": list(frf.notes), **dict(metadata or {})}
    return save_npz(path, arrays, schema=FRF_SCHEMA, metadata=meta, error=DatasetError)


def _save_mat(path: Path, frf: FRF) -> Path:
    import scipy.io

    l, m = frf.G.shape[1:]
    fields = {"Frequency": frf.f_hz, "FrequencyUnit": "Hz", "ResponseData": frf.G.transpose(1, 2, 0),
              "Ts": 1.0 / frf.fs if frf.fs else 0.0,
              "InputName": np.array(list(frf.input_names), dtype=object).reshape(m, 1),
              "OutputName": np.array(list(frf.output_names), dtype=object).reshape(l, 1),
              "Units": frf.units, "Method": frf.method}
    if has_variance(frf):
        fields["Variance"] = frf.var.transpose(1, 2, 0)
    return atomic_write(path, lambda fh: scipy.io.savemat(fh, fields, do_compression=True))


def _element(out: str, inp: str) -> str:
    return f"{out}/{inp}"


def _csv_text(frf: FRF) -> str:
    buf = io.StringIO()
    buf.write("# schema: workbench.frf/1\n")
    buf.write(f"# fs: {frf.fs!r}\n# units: {frf.units}\n# method: {frf.method}\n")
    cols = ["frequency_hz"]
    var = has_variance(frf)
    for out in frf.output_names:
        for inp in frf.input_names:
            e = _element(out, inp)
            cols += [f"{e}:re", f"{e}:im"] + ([f"{e}:var"] if var else [])
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(cols)
    for k, f in enumerate(frf.f_hz):
        row = [repr(float(f))]
        for a in range(frf.G.shape[1]):
            for b in range(frf.G.shape[2]):
                g = frf.G[k, a, b]
                row += [repr(float(g.real)), repr(float(g.imag))] + ([repr(float(frf.var[k, a, b]))] if var else [])
        w.writerow(row)
    return buf.getvalue()


def _save_uff(path: Path, frf: FRF) -> Path:
    import tempfile

    import pyuff

    sets = []
    for a, out in enumerate(frf.output_names):
        for b, inp in enumerate(frf.input_names):
            sets.append(pyuff.prepare_58(
                id1=FRF_SCHEMA, id2=_element(out, inp), id3=frf.method, id4=f"fs={frf.fs!r}", id5=frf.units,
                func_type=4, rsp_node=a + 1, rsp_dir=1, ref_node=b + 1, ref_dir=1, ord_data_type=6,
                abscissa_spacing=0, data=np.ascontiguousarray(frf.G[:, a, b]), x=np.asarray(frf.f_hz, float),
                abscissa_spec_data_type=18, ordinate_spec_data_type=0, orddenom_spec_data_type=0))
    # pyuff writes to a path: write beside the target, then move it into place atomically
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".uff", dir=path.parent if path.parent.exists()
                               else None)
    os.close(fd)
    try:
        os.unlink(tmp)
        uff = pyuff.UFF(tmp)
        uff.write_sets(sets, mode="overwrite")
        data = Path(tmp).read_bytes()
    finally:
        if os.path.exists(tmp):
            os.unlink(tmp)
    return atomic_write(path, lambda fh: fh.write(data))


# -- reading ---------------------------------------------------------------------------------
def load_frf(path: str | os.PathLike, *, fs: float | None = None) -> FRF:
    """Read an FRF file (format from the suffix, see the module docstring).

    Parameters
    ----------
    path : str or PathLike
    fs : float, optional
        Sample rate in Hz to use instead of the file's (UFF 58 carries none, a ``.mat`` may
        have ``Ts = -1``); 0 marks the response as continuous-time.

    Returns
    -------
    FRF
    """
    path = Path(path)
    fmt = _format(path)
    if not path.is_file():
        raise DatasetError(f"path: no FRF file at {str(path)!r} (no such file)")
    reader = {"npz": _load_npz, "mat": _load_mat, "csv": _load_csv, "uff": _load_uff}[fmt]
    frf = reader(path, fs)
    return frf


def _load_npz(path: Path, fs) -> FRF:
    import dataclasses

    content = load_npz(path, schema=FRF_SCHEMA, error=DatasetError, what="FRF file")
    a, md, src = content.arrays, content.metadata, repr(str(path))
    for k in ("f_hz", "G", "var"):
        if k not in a:
            raise DatasetError(f"{k}: missing from {src}, expected it in a {FRF_SCHEMA} file")
    frf = make_frf(a["f_hz"], a["G"], var=None, fs=float(a["fs"]) if "fs" in a else 0.0,
                   input_names=a["input_names"].tolist() if "input_names" in a else None,
                   output_names=a["output_names"].tolist() if "output_names" in a else None,
                   method=str(md.get("method", "imported")), units=str(md.get("units", "stage units")),
                   notes=tuple(md.get("notes", ())), source=src)
    if a["var"].shape != frf.G.shape:
        raise DatasetError(f"var: expected shape {frf.G.shape} (as G) in {src}, got {a['var'].shape}")
    changes: dict[str, Any] = {"var": np.asarray(a["var"], float)}
    for k in _OPTIONAL_ARRAYS + _LINE_ARRAYS:
        if k in a:
            changes[k] = a[k]
    for k in ("period", "n_periods", "n_transient", "noise_dof"):
        if k in a:
            changes[k] = int(a[k])
    if fs is not None:
        changes["fs"] = float(fs)
    return dataclasses.replace(frf, **changes)


def _lower_keys(d: dict) -> dict:
    return {str(k).lower(): v for k, v in d.items() if not str(k).startswith("__")}


def _first(d: dict, keys: Sequence[str]):
    for k in keys:
        if k.lower() in d:
            return k.lower(), d[k.lower()]
    return None, None


def _mat_text(v) -> str:
    a = np.asarray(v)
    if a.dtype.kind in "US":
        return "".join(str(x) for x in a.reshape(-1)).strip()
    if a.dtype == object and a.size:
        return _mat_text(a.reshape(-1)[0])
    return str(v).strip()


def _mat_names(v, n: int, field: str, src: str):
    if v is None:
        return None
    a = np.asarray(v, dtype=object).reshape(-1)
    if a.dtype.kind in "US" and n == 1:
        return [_mat_text(a)]
    names = [_mat_text(x) for x in a]
    if all(not x for x in names):
        return None
    if len(names) != n:
        raise DatasetError(f"{field}: expected {n} names in {src}, got {names}")
    return [x or f"{field[0].lower()}{i + 1}" for i, x in enumerate(names)]


def _load_mat(path: Path, fs) -> FRF:
    import scipy.io

    src = repr(str(path))
    try:
        raw = scipy.io.loadmat(path, squeeze_me=False, chars_as_strings=True)
    except (OSError, ValueError, NotImplementedError, TypeError) as exc:
        raise DatasetError(f"path: cannot read {src} as a MATLAB file ({exc}); save the frd/idfrd's fields as "
                           "plain arrays (s = struct(get(sys)); save(file, '-struct', 's'))") from exc
    d = _lower_keys(raw)
    freq_keys = ("Frequency", "w", "f_hz", "freq", "f")
    resp_keys = ("ResponseData", "response", "G", "H", "frf")
    if _first(d, freq_keys)[0] is None:
        structs = [v for v in d.values() if isinstance(v, np.ndarray) and v.dtype.names]
        if len(structs) == 1:
            s = structs[0].reshape(-1)[0]
            d = _lower_keys({n: s[n] for n in s.dtype.names})
    fk, fv = _first(d, freq_keys)
    rk, rv = _first(d, resp_keys)
    if fk is None:
        raise DatasetError(f"Frequency: missing from {src}, expected one of {list(freq_keys)} (plain arrays; found "
                           f"{sorted(d)})")
    if rk is None:
        raise DatasetError(f"ResponseData: missing from {src}, expected one of {list(resp_keys)} (found {sorted(d)})")
    f = np.asarray(fv, float).reshape(-1)
    unit_key, unit = _first(d, ("FrequencyUnit", "Units_frequency"))
    unit = _mat_text(unit).lower() if unit_key else ("hz" if fk in ("f_hz", "freq", "f") else "rad/s")
    if unit in ("hz", "1/s", "cycles/s"):
        f_hz = f
    elif unit.startswith("rad"):
        f_hz = f / (2 * np.pi)
    else:
        raise DatasetError(f"FrequencyUnit: expected 'rad/s' or 'Hz' in {src}, got {unit!r}")
    H = np.asarray(rv)
    if H.ndim == 2 and f.size not in H.shape[:1]:
        H = H[:, :, None] if H.shape[1] != f.size else H[None]
    if H.ndim == 1 or (H.ndim == 2 and H.shape[0] == 1 and H.shape[1] == f.size):
        H = H.reshape(1, 1, -1)
    if H.ndim != 3 or H.shape[2] != f.size:
        raise DatasetError(f"ResponseData: expected shape (n_out, n_in, n_freq) with n_freq = {f.size} (as "
                           f"Frequency) in {src}, got {np.shape(rv)}")
    l, m = H.shape[:2]
    var = None
    ck, cv = _first(d, ("CovarianceData",))
    vk, vv = _first(d, ("Variance", "var"))
    if ck is not None and np.size(cv):
        C = np.asarray(cv, float)
        if C.shape != (l, m, 2, 2, f.size):
            raise DatasetError(f"CovarianceData: expected shape {(l, m, 2, 2, f.size)} in {src}, got {C.shape}")
        var = (C[:, :, 0, 0] + C[:, :, 1, 1]).transpose(2, 0, 1)
    elif vk is not None:
        V = np.asarray(vv, float)
        if V.size == l * m * f.size and V.ndim < 3:
            V = V.reshape(l, m, f.size)
        if V.shape != (l, m, f.size):
            raise DatasetError(f"Variance: expected shape {(l, m, f.size)} in {src}, got {V.shape}")
        var = V.transpose(2, 0, 1)
    if fs is None:
        tk, ts = _first(d, ("Ts",))
        ts = float(np.asarray(ts, float).reshape(-1)[0]) if tk is not None and np.size(ts) else 0.0
        if ts < 0:
            raise DatasetError(f"Ts: the sample time in {src} is unspecified (-1); give the sample rate (fs=, "
                               "--fs)")
        fs = 1.0 / ts if ts > 0 else 0.0
    units = _mat_text(d["units"]) if "units" in d else "stage units"
    method = _mat_text(d["method"]) if "method" in d else "imported"
    return make_frf(f_hz, H.transpose(2, 0, 1), var=var, fs=fs,
                    input_names=_mat_names(d.get("inputname"), m, "InputName", src),
                    output_names=_mat_names(d.get("outputname"), l, "OutputName", src),
                    method=method or "imported", units=units or "stage units", source=src)


def _load_csv(path: Path, fs) -> FRF:
    src = repr(str(path))
    try:
        text = path.read_text(encoding="utf-8-sig")
    except (OSError, UnicodeDecodeError) as exc:
        raise DatasetError(f"path: cannot read {src} as a text CSV file ({exc})") from exc
    header: dict[str, str] = {}
    lines = text.splitlines()
    i = 0
    while i < len(lines) and (lines[i].startswith("#") or not lines[i].strip()):
        body = lines[i].lstrip("#").strip()
        if ":" in body:
            k, v = body.split(":", 1)
            header[k.strip().lower()] = v.strip()
        i += 1
    rows = list(csv.reader(lines[i:]))
    if not rows:
        raise DatasetError(f"header: missing from {src}, expected a row of column names (frequency_hz, "
                           "OUT/IN:re, OUT/IN:im, ...)")
    cols = [c.strip() for c in rows[0]]
    body_rows = [r for r in rows[1:] if any(x.strip() for x in r)]
    try:
        data = np.array([[float(x) for x in r] for r in body_rows], float)
    except ValueError as exc:
        raise DatasetError(f"values: expected numbers in every data row of {src} ({exc})") from exc
    if data.ndim != 2 or data.shape[0] == 0 or data.shape[1] != len(cols):
        raise DatasetError(f"values: expected rows of {len(cols)} numbers (as the header {cols[:3]}...) in {src}, "
                           f"got shape {data.shape}")
    col = {c.lower(): j for j, c in enumerate(cols)}
    if "frequency_hz" in col:
        f_hz = data[:, col["frequency_hz"]]
    elif "frequency_rad_s" in col:
        f_hz = data[:, col["frequency_rad_s"]] / (2 * np.pi)
    else:
        raise DatasetError(f"frequency_hz: missing from the header of {src}, expected a 'frequency_hz' or "
                           f"'frequency_rad_s' column, got {cols[:4]}")
    elements: dict[tuple[str, str], dict[str, int]] = {}
    for j, c in enumerate(cols):
        if ":" not in c or "/" not in c.split(":", 1)[0]:
            continue
        name, part = c.rsplit(":", 1)
        out, inp = (s.strip() for s in name.split("/", 1))
        elements.setdefault((out, inp), {})[part.strip().lower()] = j
    if not elements:
        raise DatasetError(f"columns: expected OUT/IN:re and OUT/IN:im (or :mag and :phase_deg) columns in {src}, "
                           f"got {cols}")
    outs = list(dict.fromkeys(o for o, _ in elements))
    ins = list(dict.fromkeys(i_ for _, i_ in elements))
    H = np.zeros((f_hz.size, len(outs), len(ins)), complex)
    V = np.full(H.shape, np.nan)
    for a, o in enumerate(outs):
        for b, i_ in enumerate(ins):
            parts = elements.get((o, i_))
            if parts is None:
                raise DatasetError(f"columns: expected the element {o}/{i_} in {src} (every output against every "
                                   "input), got none")
            if "re" in parts and "im" in parts:
                H[:, a, b] = data[:, parts["re"]] + 1j * data[:, parts["im"]]
            elif "mag" in parts and ("phase_deg" in parts or "phase_rad" in parts):
                ph = data[:, parts["phase_deg"]] * np.pi / 180 if "phase_deg" in parts else data[:, parts["phase_rad"]]
                H[:, a, b] = data[:, parts["mag"]] * np.exp(1j * ph)
            else:
                raise DatasetError(f"columns: expected {o}/{i_}:re and :im, or :mag and :phase_deg, in {src}, got "
                                   f"{sorted(parts)}")
            if "var" in parts:
                V[:, a, b] = data[:, parts["var"]]
    if fs is None:
        try:
            fs = float(header.get("fs", 0.0) or 0.0)
        except ValueError as exc:
            raise DatasetError(f"fs: expected a number in the header of {src}, got {header['fs']!r}") from exc
    known = np.isfinite(V)
    if np.any(known) and not np.all(known):
        raise DatasetError(f"var: expected a :var column for every element or none in {src}")
    return make_frf(f_hz, H, var=V if np.all(known) else None, fs=fs, input_names=ins, output_names=outs,
                    method=header.get("method", "imported"), units=header.get("units", "stage units"), source=src)


def _load_uff(path: Path, fs) -> FRF:
    import pyuff

    src = repr(str(path))
    try:
        sets = pyuff.UFF(str(path)).read_sets()
    except Exception as exc:  # pyuff raises bare Exceptions on malformed files
        raise DatasetError(f"path: cannot read {src} as a universal file ({exc})") from exc
    if isinstance(sets, dict):
        sets = [sets]
    sets = [s for s in sets if int(s.get("type", 0)) == 58]
    if not sets:
        raise DatasetError(f"type: expected dataset 58 (function at nodal DOF) in {src}, found none")
    frfs = [s for s in sets if int(s.get("func_type", 0)) == 4]
    if not frfs:
        raise DatasetError(f"func_type: expected 4 (frequency response function) in the dataset-58 functions of "
                           f"{src}, got {sorted({int(s.get('func_type', 0)) for s in sets})}")
    x0 = np.asarray(frfs[0]["x"], float)
    outs: dict[tuple, str] = {}
    ins: dict[tuple, str] = {}
    cells: dict[tuple, np.ndarray] = {}
    for s in frfs:
        x = np.asarray(s["x"], float)
        if x.shape != x0.shape or not np.allclose(x, x0, rtol=1e-9, atol=0):
            raise DatasetError(f"x: expected the same frequencies in every function of {src}, got {x.size} vs "
                               f"{x0.size} points")
        o = (int(s["rsp_node"]), int(s["rsp_dir"]))
        i_ = (int(s["ref_node"]), int(s["ref_dir"]))
        label = str(s.get("id2", "")).strip()
        if "/" in label:
            on, inn = (t.strip() for t in label.split("/", 1))
        else:
            on, inn = f"{o[0]}:{o[1]:+d}", f"{i_[0]}:{i_[1]:+d}"
        outs.setdefault(o, on)
        ins.setdefault(i_, inn)
        cells[(o, i_)] = np.asarray(s["data"]).astype(complex)
    H = np.zeros((x0.size, len(outs), len(ins)), complex)
    for a, o in enumerate(outs):
        for b, i_ in enumerate(ins):
            if (o, i_) not in cells:
                raise DatasetError(f"rsp_node: expected a function for every response/reference pair in {src}, "
                                   f"missing {outs[o]}/{ins[i_]}")
            H[:, a, b] = cells[(o, i_)]
    if int(frfs[0].get("abscissa_spec_data_type", 18)) not in (18, 0):
        raise DatasetError(f"abscissa_spec_data_type: expected 18 (frequency, Hz) in {src}, got "
                           f"{frfs[0].get('abscissa_spec_data_type')}")
    keep = x0 > 0   # analysers often store the DC line
    if fs is None:
        fs = 0.0
        tag = str(frfs[0].get("id4", ""))
        if tag.strip().startswith("fs="):
            try:
                fs = float(tag.strip()[3:].split()[0])
            except ValueError as exc:
                raise DatasetError(f"id4: expected 'fs=<Hz>' in {src}, got {tag!r}") from exc
    method = str(frfs[0].get("id3", "")).strip() if str(frfs[0].get("id1", "")).strip() == FRF_SCHEMA else "imported"
    units = str(frfs[0].get("id5", "")).strip() if method != "imported" else "stage units"
    return make_frf(x0[keep], H[keep], fs=fs, input_names=list(ins.values()), output_names=list(outs.values()),
                    method=method or "imported", units=units or "stage units", source=src)
