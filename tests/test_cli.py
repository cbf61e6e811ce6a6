"""The ``experiment`` and ``demo`` commands, the report builder and the FRF figures."""

from __future__ import annotations

import re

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


def test_demo_command_writes_report(tmp_path):
    out = tmp_path / "demo"
    assert main(["demo", "--out", str(out), "--quiet"]) == 0
    for name in ("dataset.npz", "identified_model.npz", "fitted_model.npz", "index.md", "index.html"):
        assert (out / name).is_file()
    md = (out / "index.md").read_text()
    for section in ("Closed-loop experiment", "Nonparametric FRF", "Closed-loop subspace identification (ORT)",
                    "Modal analysis of the identified model", "Structured modal fit", "Fitted model against the stage",
                    "Controllers designed on the fitted model, closed on the simulated stage"):
        assert f"## {section}\n" in md, section
    figs = re.findall(r"!\[[^\]]*\]\(([^)]+)\)", md)
    assert len(figs) >= 8
    for f in figs:
        data = (out / f).read_bytes()
        assert data[:8] == b"\x89PNG\r\n\x1a\n" and len(data) > 10_000
    html = (out / "index.html").read_text()
    assert html.count("<img ") == len(figs) and "<table>" in html
    # the report's own numbers: the default experiment meets the FRF targets, the automatic
    # order is the stage's 16, both verdicts appear and the paper's criteria agree with PBH
    frac = float(re.search(r"lines within 1 % \(2 Hz - 3 kHz\) \| ([0-9.]+)%", md).group(1))
    assert frac >= 90.0
    assert "Automatic order **16**" in md
    assert "Paper criteria (Lemmas 1, 2): controllable yes, observable yes" in md
    assert "Exact PBH test: controllable yes, observable yes" in md
    assert "Paper criteria and exact PBH rank tests agree" in md
    assert load_dataset(out / "dataset.npz").n_experiments == 6
    # the controllers, designed on the fitted model, meet every control target on the stage
    def section(title):
        start = md.index(f"## {title}")
        end = md.find("\n## ", start + 1)
        return md[start:end if end > 0 else None]

    met = re.findall(r"\| (yes|NO) \|", section("Control targets on the simulated stage"))
    assert len(met) == 7 and "NO" not in met, met
    # the MPC's unconstrained equivalent meets the same targets; the bounded scan holds its bounds
    met = re.findall(r"\| (yes|NO) \|", section("MPC designed on the fitted model: linear equivalent"))
    assert len(met) == 6 and "NO" not in met, met   # the pole placement's specification, one row per target
    assert "NO" not in section("MPC designed on the fitted model: bounded scan")
    for name in ("controller_baseline.npz", "controller_pole_placement.npz", "controller_mpc.npz"):
        assert (out / name).is_file()
    # the fitted model file round-trips into a modal model with the stage's flexible modes
    from workbench.fit import load_fitted_model

    fitted = load_fitted_model(out / "fitted_model.npz")
    f = np.sort(fitted.frequency_hz[fitted.indices("flexible")])
    np.testing.assert_allclose(f, [918.4, 1031.5], rtol=1e-4)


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
