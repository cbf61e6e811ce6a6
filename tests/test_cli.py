"""The ``experiment`` and ``demo`` commands, the report builder and the FRF figures (what the demo
writes: tests/test_demo_regression.py)."""

from __future__ import annotations

import numpy as np
import pytest

from workbench.cli import main
from workbench.data import load_dataset
from workbench.errors import ConfigError
from workbench.report import Report


def test_experiment_command_writes_dataset(tmp_path, capsys):
    out = tmp_path / "exp.npz"
    code = main(["experiment", "--out", str(out), "--fs", "2000", "--periods", "4", "--seed", "3",
                 "--noise", "0.05", "--effect", "delay:seconds=5e-4", "--quiet"])
    assert code == 0 and out.is_file()
    ds = load_dataset(out)
    assert ds.fs == 2000.0 and ds.period == 2000 and ds.n_periods == 4 and ds.n_experiments == 6
    assert ds.r.shape == ds.u.shape == ds.y.shape == (6, 8000, 6) and ds.r_entry == "input"
    md = ds.metadata
    assert md["seed"] == 3 and md["config"]["noise"] == 0.05 and md["config"]["band"] == [1.0, 800.0]
    assert len(md["effects"]) == 1 and "delay" in md["effects"][0]
    assert "wrote" in capsys.readouterr().err
    # the same command with the same seed gives the same data
    out2 = tmp_path / "exp2.npz"
    main(["experiment", "--out", str(out2), "--fs", "2000", "--periods", "4", "--seed", "3", "--noise", "0.05",
          "--effect", "delay:seconds=5e-4", "--quiet"])
    np.testing.assert_array_equal(load_dataset(out2).y, ds.y)


def test_experiment_command_rejects_bad_input(tmp_path, capsys):
    out = tmp_path / "x.npz"
    assert main(["experiment", "--out", str(out), "--effect", "warp:speed=9", "--quiet"]) == 2
    assert "effect: expected one of" in capsys.readouterr().err
    assert main(["experiment", "--out", str(out), "--noise", "-1", "--quiet"]) == 2
    assert "noise" in capsys.readouterr().err
    assert not out.exists()


@pytest.mark.parametrize("command", ["experiment", "demo"])
def test_help(command, capsys):
    with pytest.raises(SystemExit) as exc:
        main([command, "--help"])
    assert exc.value.code == 0
    text = capsys.readouterr().out
    assert "--out" in text and "usage: workbench " + command in text


def test_demo_command_runs_the_pipeline(tmp_path, monkeypatch, capsys):
    """``workbench demo`` is ``run_demo`` with the command's options; what the demo writes is
    checked once, on the demo of tests/test_demo_regression.py."""
    import types

    import workbench.pipeline

    calls = []

    def fake(out, rng, progress):
        calls.append((out, rng, progress))
        return types.SimpleNamespace(results={"report": {"path": f"{out}/index.html"}})

    monkeypatch.setattr(workbench.pipeline, "run_demo", fake)
    assert main(["demo", "--out", str(tmp_path / "d"), "--seed", "3", "--quiet"]) == 0
    assert main(["demo", "--out", str(tmp_path / "e")]) == 0
    assert calls == [(str(tmp_path / "d"), 3, False), (str(tmp_path / "e"), 0, True)]
    assert f"wrote {tmp_path / 'd'}/index.html" in capsys.readouterr().err


def test_report_renders_text_tables_and_figures(tmp_path):
    from matplotlib.figure import Figure

    fig = Figure()
    fig.subplots().plot([0, 1], [1, 0])
    rep = Report("Title <&>")
    rep.add_section("First", "Some *text* with `code`.\n\n- one\n- two", table=[["a", "b"], [1, 2.5]])
    rep.add_section("Second", figures=[fig], captions=["a line"])
    path = rep.write(tmp_path)
    html = path.read_text()
    assert "Title &lt;&amp;&gt;" in html and "<em>text</em>" in html and "<code>code</code>" in html
    assert "<li>one</li>" in html and "<td>2.5</td>" in html
    md = (tmp_path / "index.md").read_text()
    assert "| a | b |" in md and "| 1 | 2.5 |" in md and "![a line](" in md
    assert len(list(tmp_path.glob("*.png"))) == 1


def test_report_input_errors():
    rep = Report("r")
    with pytest.raises(ConfigError, match="table: expected columns of equal length"):
        rep.add_section("s", table={"a": [1, 2], "b": [1]})
    with pytest.raises(ConfigError, match="figures\\[0\\]"):
        rep.add_section("s", figures=[42])
    with pytest.raises(ConfigError, match="captions"):
        rep.add_section("s", figures=["x.png"], captions=["a", "b"])


def test_bode_grid_draws_measurement_model_and_band():
    from workbench.plots.frf import bode_grid

    f = np.linspace(1, 100, 50)
    G = np.ones((50, 2, 3), complex)
    fig = bode_grid((f, G), model=2 * G, var=np.full(G.shape, 0.01))
    axes = fig.get_axes()
    assert len(axes) == 6
    ax = axes[0]
    assert len(ax.get_lines()) == 2 and len(ax.collections) == 1
    np.testing.assert_allclose(ax.get_lines()[1].get_ydata(), 20 * np.log10(2.0))
    with pytest.raises(ConfigError, match="model: expected a response of shape"):
        bode_grid((f, G), model=np.ones((50, 3, 3)))
