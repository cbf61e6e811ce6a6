"""Datasets: validation, period views, NPZ/MAT/CSV round trips, loader errors, atomic writes."""

from __future__ import annotations

import json

import numpy as np
import pytest
import scipy.io
import scipy.signal
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from workbench import _dataset_files
from workbench.data import SCHEMA, Dataset, load_dataset, save_dataset
from workbench.errors import DatasetError, WorkbenchError


def _ds(n_exp=2, n_periods=3, period=64, m=2, l=3, n_r=2, seed=0, **kw) -> Dataset:
    rng = np.random.default_rng(seed)
    n = n_periods * (period or 64)
    base = dict(
        fs=2000.0,
        r=rng.standard_normal((n_exp, n, n_r)),
        u=rng.standard_normal((n_exp, n, m)),
        y=rng.standard_normal((n_exp, n, l)),
        period=period,
        input_names=[f"F{i}" for i in range(m)],
        output_names=[f"x{i}" for i in range(l)],
        reference_names=[f"x{i}" for i in range(n_r)],  # setpoints named like the outputs
        r_entry="reference",
        metadata={"source": "test", "seed": seed, "levels": [0.1, 0.2]},
    )
    base.update(kw)
    return Dataset(**base)


def _same(a: Dataset, b: Dataset) -> None:
    for k in ("r", "u", "y"):
        np.testing.assert_array_equal(getattr(a, k), getattr(b, k))
    assert (a.fs, a.period, a.r_entry) == (b.fs, b.period, b.r_entry)
    assert (a.input_names, a.output_names, a.reference_names) == (b.input_names, b.output_names, b.reference_names)
    assert a.metadata == b.metadata


# -- the type ------------------------------------------------------------------------------
def test_sizes_time_and_defaults():
    ds = Dataset(fs=100.0, r=np.zeros((40, 1)), u=np.zeros((40, 2)), y=np.ones((40, 3)), period=10)
    assert (ds.n_experiments, ds.n_samples, ds.n_references, ds.n_inputs, ds.n_outputs) == (1, 40, 1, 2, 3)
    assert ds.u.shape == (1, 40, 2) and ds.n_periods == 4
    assert ds.input_names == ("u1", "u2") and ds.output_names == ("y1", "y2", "y3")
    assert ds.reference_names == ("r1",) and ds.r_entry is None and ds.metadata == {}
    np.testing.assert_allclose(np.diff(ds.t), 0.01)
    assert repr(ds) == ("Dataset(fs=100 Hz, n_experiments=1, n_samples=40, period=10, r_entry=None, "
                        "r=['r1'], u=['u1', 'u2'], y=['y1', 'y2', 'y3'])")
    assert ds.t[0] == 0 and ds.t.shape == (40,)


def test_metadata_is_a_json_copy():
    md = {"seed": np.int64(3), "gains": np.array([1.0, 2.0]), "nested": {"a": (1, 2)}}
    ds = Dataset(fs=1.0, r=np.ones((4, 1)), u=np.ones((4, 1)), y=np.ones((4, 1)), metadata=md)
    assert ds.metadata == {"seed": 3, "gains": [1.0, 2.0], "nested": {"a": [1, 2]}}
    md["nested"]["a"] = "changed"
    assert ds.metadata["nested"]["a"] == [1, 2]
    with pytest.raises(DatasetError, match="metadata: .*Out of range float"):
        ds.replace(metadata={"x": float("nan")})


def test_arrays_are_owned_and_read_only():
    u = np.ones((20, 1))
    ds = Dataset(fs=1.0, r=u, u=u, y=u)
    u[0, 0] = 5.0
    assert ds.u[0, 0, 0] == 1.0
    with pytest.raises(ValueError):
        ds.y[0, 0, 0] = 2.0


def test_periods_recover_a_known_frequency_response():
    """Averaging the periods of a periodic steady state gives the system's FRF exactly."""
    period, fs = 128, 1000.0
    b, a = [0.0, 0.2], [1.0, -0.8]  # y[k] = 0.8 y[k-1] + 0.2 u[k-1]
    rng = np.random.default_rng(3)
    one = rng.standard_normal(period)
    u = np.tile(one, 12)
    y = scipy.signal.lfilter(b, a, u)
    noise = 1e-3 * rng.standard_normal(u.size)
    ds = Dataset(fs=fs, r=u[:, None], u=u[:, None], y=(y + noise)[:, None], period=period, r_entry="input")
    p = ds.periods()
    assert p.y.shape == (1, 12, period, 1) and np.shares_memory(p.y, ds.y)
    np.testing.assert_array_equal(p.u[0, 5, :, 0], one)
    yp = p.y[0, 4:, :, 0].mean(axis=0)  # drop the transient periods
    k = np.arange(1, period // 2)
    G = np.fft.rfft(yp)[k] / np.fft.rfft(one)[k]
    _, G_true = scipy.signal.freqz(b, a, worN=2 * np.pi * k / period)
    np.testing.assert_allclose(G, G_true, rtol=0.05, atol=2e-3)


def test_experiment_and_replace():
    ds = _ds(n_exp=3)
    e = ds.experiment(-1)
    assert e.n_experiments == 1 and e.input_names == ds.input_names
    np.testing.assert_array_equal(e.y[0], ds.y[2])
    np.testing.assert_array_equal(ds.experiment(1).u[0], ds.u[1])
    with pytest.raises(DatasetError, match=r"i: .*\[-3, 3\).* 3"):
        ds.experiment(3)
    d2 = ds.replace(fs=500.0)
    assert d2.fs == 500.0 and ds.fs == 2000.0
    with pytest.raises(DatasetError, match="period"):
        ds.replace(period=100)
    with pytest.raises(DatasetError, match="fss"):
        ds.replace(fss=1.0)


def test_open_loop_representation():
    rng = np.random.default_rng(1)
    u = rng.standard_normal((100, 1))
    ds = Dataset.open_loop(50.0, u, 3 * u, input_names=["torque"], output_names=["acc"])
    assert ds.r_entry == "input" and ds.reference_names == ("torque",)
    assert ds.metadata["loop"] == "open"
    np.testing.assert_array_equal(ds.r, ds.u)


BAD_NAN = np.ones((50, 2))
BAD_NAN[7, 1] = np.nan
BAD_INF = np.ones((50, 2))
BAD_INF[3, 0] = -np.inf


@pytest.mark.parametrize(
    "change, field, found",
    [
        (dict(r=BAD_NAN), "r", "nan"),
        (dict(u=BAD_INF), "u", "-inf"),
        (dict(y=np.full((50, 3), np.nan)), "y", "150 NaN"),
        (dict(u=np.ones((2, 50, 2))), "u", "got 2"),
        (dict(y=np.ones((49, 3))), "y", "got 49"),
        (dict(input_names=["a"]), "input_names", "got 1"),
        (dict(output_names=["a", "b", "c", "d"]), "output_names", "got 4"),
        (dict(reference_names=["p", "p"]), "reference_names", "'p'"),
        (dict(period=20), "period", "20"),
        (dict(period=50), "period", "got 1"),
        (dict(period=-5), "period", "-5"),
        (dict(period=12.5), "period", "12.5"),
        (dict(fs=0.0), "fs", "0.0"),
        (dict(fs=-10.0), "fs", "-10"),
        (dict(fs=float("nan")), "fs", "nan"),
        (dict(r=None), "r", "None"),
        (dict(r=np.zeros((0, 2))), "r", "(0, 2)"),
        (dict(u=np.ones(50)), "u", "(50,)"),
        (dict(r_entry="setpoint"), "r_entry", "'setpoint'"),
        (dict(metadata={"a": object()}), "metadata", "object"),
    ],
)
def test_validation_names_field_and_value(change, field, found):
    base = dict(fs=10.0, r=np.ones((50, 2)), u=np.ones((50, 2)), y=np.ones((50, 3)), period=10)
    base.update(change)
    with pytest.raises(DatasetError) as info:
        Dataset(**base)
    msg = str(info.value)
    assert msg.startswith(f"{field}:"), msg
    assert found in msg, msg
    assert isinstance(info.value, WorkbenchError)


# -- round trips ---------------------------------------------------------------------------
@pytest.mark.parametrize("suffix", [".npz", ".mat", ".NPZ"])
def test_round_trip_binary(tmp_path, suffix):
    ds = _ds(n_exp=3)
    out = save_dataset(tmp_path / f"d{suffix}", ds)
    assert out.is_file() and not [p for p in tmp_path.iterdir() if p.name.endswith(".tmp")]
    _same(load_dataset(out), ds)


def test_npz_is_stored_uncompressed_at_full_precision(tmp_path):
    """The choice is explicit (``NPZ_COMPRESSED``, docs/dataset.md): deflate saves ~4 % on
    measured signals at ~50x the writing time; the signals stay float64; a compressed archive
    is read as well."""
    import zipfile

    ds = _ds(n_exp=2)
    out = save_dataset(tmp_path / "d.npz", ds)
    assert _dataset_files.NPZ_COMPRESSED is False
    with zipfile.ZipFile(out) as z:
        assert {i.compress_type for i in z.infolist()} == {zipfile.ZIP_STORED}
    with np.load(out, allow_pickle=False) as f:
        assert {f[k].dtype for k in ("r", "u", "y")} == {np.dtype(np.float64)}
        np.savez_compressed(tmp_path / "c.npz", **{k: f[k] for k in f.files})
    _same(load_dataset(tmp_path / "c.npz"), ds)


@pytest.mark.parametrize("suffix", [".npz", ".mat"])
def test_round_trip_without_r_entry_single_signal(tmp_path, suffix):
    ds = _ds(n_exp=2, m=1, l=1, n_r=1, period=0, r_entry=None, metadata={})
    _same(load_dataset(save_dataset(tmp_path / f"d{suffix}", ds)), ds)


def test_csv_names_that_look_like_syntax(tmp_path):
    ds = _ds(n_exp=1, m=1, l=2, n_r=1, reference_names=["#F"], input_names=["t"], output_names=["a,b", 'q"'])
    _same(load_dataset(save_dataset(tmp_path / "odd.csv", ds)), ds)


def test_round_trip_csv(tmp_path):
    ds = _ds(n_exp=1)  # reference names clash with output names: columns are taken by position
    path = save_dataset(tmp_path / "d.csv", ds)
    text = path.read_text()
    assert text.startswith(f'# schema: "{SCHEMA}"') and "\nt,x0,x1,F0,F1,x0,x1,x2\n" in text
    _same(load_dataset(path), ds)
    with pytest.raises(DatasetError, match="ds: a CSV file holds one experiment, got 2"):
        save_dataset(tmp_path / "e.csv", _ds(n_exp=2))


def test_csv_by_column_name_with_keywords(tmp_path):
    rng = np.random.default_rng(5)
    n, fs = 60, 250.0
    r, u, y = rng.standard_normal((3, n))
    p = tmp_path / "user.csv"
    lines = ["y_meas,ref,force,t"]
    lines += [f"{float(y[k])!r},{float(r[k])!r},{float(u[k])!r},{k / fs!r}" for k in range(n)]
    p.write_text("\n".join(lines) + "\n")
    ds = load_dataset(p, inputs=["force"], outputs=["y_meas"], references=["ref"], period=20, r_entry="input")
    assert ds.fs == pytest.approx(fs)  # from the t column
    np.testing.assert_array_equal(ds.y[0, :, 0], y)
    np.testing.assert_array_equal(ds.r[0, :, 0], r)
    assert (ds.input_names, ds.n_periods, ds.r_entry) == (("force",), 3, "input")
    # header lines instead of keywords, comma-separated lists, keywords override the header
    p.write_text("# fs: 250\n# inputs: force\n# outputs: y_meas\n# references: ref\n# period: 30\n" + "\n".join(lines))
    assert load_dataset(p).period == 30 and load_dataset(p, period=20).period == 20


def test_csv_open_loop(tmp_path):
    p = tmp_path / "ol.csv"
    p.write_text("u,y\n" + "\n".join(f"{np.sin(k)},{np.cos(k)}" for k in range(30)))
    ds = load_dataset(p, fs=1.0, inputs=["u"], outputs=["y"], open_loop=True)
    assert ds.r_entry == "input" and ds.metadata == {"loop": "open"}
    np.testing.assert_array_equal(ds.r, ds.u)
    np.testing.assert_allclose(ds.u[0, :, 0], np.sin(np.arange(30)))


def test_daisy_robot_arm_loads_as_open_loop(tmp_path, robot_arm_csv):
    DAISY = robot_arm_csv
    ds = load_dataset(DAISY, fs=1.0, inputs=["u"], outputs=["y"], open_loop=True)
    assert (ds.n_experiments, ds.n_samples, ds.n_inputs, ds.n_outputs) == (1, 1024, 1, 1)
    assert ds.r_entry == "input" and ds.fs == 1.0
    np.testing.assert_array_equal(ds.r, ds.u)
    raw = np.loadtxt(DAISY, delimiter=",", skiprows=1)
    np.testing.assert_array_equal(ds.y[0, :, 0], raw[:, 1])
    _same(load_dataset(save_dataset(tmp_path / "daisy.npz", ds)), ds)


def test_mat_written_by_matlab_conventions(tmp_path):
    """2-D signals with a dropped trailing singleton, row vectors and char-matrix names."""
    rng = np.random.default_rng(2)
    r, u = rng.standard_normal((2, 3, 40))  # (n_exp, n_samples): one channel each, 3 experiments
    y = rng.standard_normal((3, 40, 2))
    p = tmp_path / "m.mat"
    scipy.io.savemat(p, dict(schema=SCHEMA, fs=100.0, period=20, r=r, u=u, y=y,
                             input_names=["force"], output_names=["xa", "xb"]))  # char matrix
    ds = load_dataset(p)
    assert ds.r.shape == (3, 40, 1) and ds.u.shape == (3, 40, 1) and ds.y.shape == (3, 40, 2)
    assert ds.input_names == ("force",) and ds.output_names == ("xa", "xb") and ds.r_entry is None
    np.testing.assert_array_equal(ds.u[:, :, 0], u)
    row = rng.standard_normal((1, 40))
    scipy.io.savemat(p, dict(schema=SCHEMA, fs=1.0, period=0, r=row, u=row, y=2 * row.T))
    ds = load_dataset(p)
    assert ds.u.shape == (1, 40, 1)
    np.testing.assert_array_equal(ds.y[0, :, 0], 2 * row[0])


# -- loader errors -------------------------------------------------------------------------
def _npz(path, **fields):
    with open(path, "wb") as fh:
        np.savez(fh, **fields)
    return path


def _valid_fields():
    z = np.zeros((1, 20, 1))
    return dict(schema=np.array(SCHEMA), fs=np.array(10.0), period=np.array(0), r=z, u=z, y=z)


@pytest.mark.parametrize("fmt", ["npz", "mat"])
@pytest.mark.parametrize(
    "change, field, found",
    [
        (dict(schema="workbench.dataset/9"), "schema", "workbench.dataset/9"),
        (dict(schema=None), "schema", "missing"),
        (dict(fs=None), "fs", "missing"),
        (dict(period=None), "period", "missing"),
        (dict(r=None), "r", "missing"),
        (dict(u=None), "u", "missing"),
        (dict(y=None), "y", "missing"),
        (dict(extra=np.ones(3)), "extra", "unknown"),
        (dict(fs=np.array(-1.0)), "fs", "-1.0"),
        (dict(fs=np.ones(2)), "fs", ("(2,)", "(1, 2)")),
        (dict(u=np.full((1, 20, 1), np.inf)), "u", "inf"),
        (dict(y=np.zeros((1, 19, 1))), "y", "got 19"),
        (dict(period=np.array(3)), "period", "3"),
        (dict(input_names=np.array(["a", "b"])), "input_names", "got 2"),
        (dict(r_entry=np.array("plant")), "r_entry", "'plant'"),
        (dict(metadata=np.array("{not json")), "metadata", "{not json"),
    ],
)
def test_loader_errors_name_the_field(tmp_path, fmt, change, field, found):
    fields = _valid_fields()
    for k, v in change.items():
        if v is None:
            fields.pop(k)
        else:
            fields[k] = v
    path = tmp_path / f"bad.{fmt}"
    if fmt == "npz":
        _npz(path, **fields)
    else:
        scipy.io.savemat(path, fields)
    with pytest.raises(DatasetError) as info:
        load_dataset(path)
    msg = str(info.value)
    assert msg.startswith(f"{field}:") and any(f in msg for f in np.atleast_1d(found)), msg
    assert path.name in msg, msg


@pytest.mark.parametrize(
    "name, content, found",
    [
        ("d.txt", b"1,2\n", "d.txt"),
        ("d", b"", "'"),
        ("noise.npz", b"\x00\x01 not a zip archive" * 10, "noise.npz"),
        ("noise.mat", b"MATLAB? no" * 30, "noise.mat"),
        ("binary.csv", b"\xff\xfe\x00\x81\x00" * 10, "binary.csv"),
        ("empty.csv", b"", "empty.csv"),
    ],
)
def test_not_a_dataset(tmp_path, name, content, found):
    path = tmp_path / name
    path.write_bytes(content)
    with pytest.raises(DatasetError) as info:
        load_dataset(path)
    assert str(info.value).startswith("path:") and found in str(info.value)


def test_missing_file_and_array_file(tmp_path):
    with pytest.raises(DatasetError, match=r"path: expected an existing file, got .*nope\.npz.*not found"):
        load_dataset(tmp_path / "nope.npz")
    with pytest.raises(DatasetError, match="path: .*a directory"):
        load_dataset(tmp_path.joinpath("dir.mat").mkdir() or tmp_path / "dir.mat")
    with open(tmp_path / "arr.npz", "wb") as fh:
        np.save(fh, np.ones(3))  # a plain .npy array under an .npz name
    with pytest.raises(DatasetError, match=r"path: cannot read .*arr\.npz"):
        load_dataset(tmp_path / "arr.npz")
    with pytest.raises(DatasetError, match=r"fs: keyword applies to CSV files only"):
        load_dataset(save_dataset(tmp_path / "ok.npz", _ds()), fs=3.0)
    with pytest.raises(DatasetError, match="path: expected a file ending in .npz, .mat or .csv"):
        save_dataset(tmp_path / "x.h5", _ds())
    with pytest.raises(DatasetError, match="ds: expected a Dataset, got dict"):
        save_dataset(tmp_path / "x.npz", {})


CSV_BODY = "t,r1,u1,y1\n" + "\n".join(f"{k / 10},{k},{2 * k},{3 * k}" for k in range(20)) + "\n"
CSV_HEAD = "# fs: 10\n# references: r1\n# inputs: u1\n# outputs: y1\n"


@pytest.mark.parametrize(
    "text, kw, field, found",
    [
        (CSV_BODY, dict(outputs=["y1"], references=["r1"]), "inputs", "none"),
        (CSV_BODY, dict(inputs=["u1"], references=["r1"]), "outputs", "none"),
        (CSV_BODY, dict(inputs=["u1"], outputs=["y1"]), "references", "none"),
        (CSV_BODY, dict(inputs=["u9"], outputs=["y1"], references=["r1"]), "inputs", "'u9' not found"),
        (CSV_BODY.replace("t,", "sample,"), dict(inputs=["u1"], outputs=["y1"], references=["r1"]), "fs", "none"),
        (CSV_HEAD + CSV_BODY, dict(fs=20.0), "t", "0.05"),
        (CSV_HEAD + CSV_BODY.replace("1.2,", "1.7,"), {}, "t", "uniformly"),
        ('# schema: "workbench.dataset/0"\n' + CSV_HEAD + CSV_BODY, {}, "schema", "workbench.dataset/0"),
        ("# perod: 4\n" + CSV_HEAD + CSV_BODY, {}, "perod", "unknown"),
        (CSV_HEAD + CSV_BODY + "2.0,1,2\n", {}, "path", "got 3 on line"),
        (CSV_HEAD + CSV_BODY.replace("1.1,11,22,33", "1.1,11,22,abc"), {}, "y1", "'abc'"),
        (CSV_HEAD + CSV_BODY.replace("1.1,11,22,33", "1.1,11,22,nan"), {}, "y", "found nan at"),
        (CSV_HEAD + CSV_BODY, dict(period=3), "period", "3"),
        (CSV_HEAD + CSV_BODY, dict(open_loop=True), "open_loop", "['r1']"),
        (CSV_HEAD + "t,r1,u1,y1\n", {}, "path", "data rows"),
        ("# fs: 10\n", {}, "path", "header row"),
    ],
)
def test_csv_loader_errors(tmp_path, text, kw, field, found):
    path = tmp_path / "bad.csv"
    path.write_text(text)
    with pytest.raises(DatasetError) as info:
        load_dataset(path, **kw)
    msg = str(info.value)
    assert msg.startswith(f"{field}:") and found in msg, msg


# -- atomic writes -------------------------------------------------------------------------
@pytest.mark.parametrize("suffix, target", [(".npz", "write_npz"), (".mat", "write_mat"), (".csv", "csv_text")])
def test_writer_is_atomic(tmp_path, monkeypatch, suffix, target):
    path = tmp_path / f"data{suffix}"
    old = _ds(n_exp=1, seed=1)
    save_dataset(path, old)
    before = path.read_bytes()
    real = getattr(_dataset_files, target)

    def crash(*args):
        if target == "csv_text":
            real(*args)  # the text is complete, the failure comes before it reaches the file
        else:
            real(*args)
            args[0].write(b"partial")  # half a file has reached the disk
        raise OSError("disk full")

    monkeypatch.setattr(_dataset_files, target, crash)
    with pytest.raises(OSError, match="disk full"):
        save_dataset(path, _ds(n_exp=1, seed=2))
    assert path.read_bytes() == before  # the old file is untouched
    assert sorted(p.name for p in tmp_path.iterdir()) == [path.name]  # no temporary left
    with pytest.raises(OSError):
        save_dataset(tmp_path / f"new{suffix}", _ds(n_exp=1))
    assert not (tmp_path / f"new{suffix}").exists()
    monkeypatch.undo()
    _same(load_dataset(path), old)


def test_metadata_is_json_in_the_file(tmp_path):
    ds = _ds(metadata={"fs_nominal": 2000, "note": "ünïcode", "nested": {"a": [1, 2.5]}})
    with np.load(save_dataset(tmp_path / "m.npz", ds)) as z:
        assert json.loads(str(z["metadata"])) == ds.metadata
        assert str(z["schema"]) == SCHEMA and z["input_names"].tolist() == ["F0", "F1"]
    assert load_dataset(tmp_path / "m.npz").metadata["note"] == "ünïcode"


_NAME = st.text(st.characters(blacklist_categories=("Cc", "Cs", "Zs", "Zl", "Zp")), min_size=1, max_size=6)


@settings(max_examples=25, deadline=None, derandomize=True, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(
    n_r=st.integers(1, 3), m=st.integers(1, 3), l=st.integers(1, 3), n_periods=st.integers(2, 4),
    period=st.integers(1, 9), data=st.data(),
)
def test_round_trip_property(tmp_path, n_r, m, l, n_periods, period, data):
    """Any valid one-experiment dataset, with arbitrary names and values, survives all formats."""
    names = {k: data.draw(st.lists(_NAME, min_size=n, max_size=n, unique=True), label=k)
             for k, n in (("reference_names", n_r), ("input_names", m), ("output_names", l))}
    values = st.floats(allow_nan=False, allow_infinity=False, width=64)
    n = n_periods * period
    arr = {k: np.array(data.draw(st.lists(values, min_size=n * c, max_size=n * c), label=k)).reshape(n, c)
           for k, c in (("r", n_r), ("u", m), ("y", l))}
    fs = data.draw(st.floats(1e-3, 1e6), label="fs")
    ds = Dataset(fs=fs, period=period, r_entry=data.draw(st.sampled_from([None, "input", "reference"])),
                 metadata={"names": list(names["input_names"])}, **arr, **names)
    for suffix in (".npz", ".mat", ".csv"):
        _same(load_dataset(save_dataset(tmp_path / f"p{suffix}", ds)), ds)
