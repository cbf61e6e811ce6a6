"""The front door: ``import workbench as wb`` gives the whole pipeline, and the README's
Python example (which uses nothing else) runs."""

from __future__ import annotations

import re
from pathlib import Path

import pytest

import workbench as wb

README = Path(__file__).resolve().parents[1] / "README.md"

PIPELINE = ["Stage", "effects", "fit", "identify", "ExperimentConfig", "run_experiment", "load_dataset",
            "save_dataset", "estimate_frf", "identify_ort", "to_modal", "fit_dataset", "load_model", "save_model",
            "design", "loop_metrics", "to_control", "from_control", "paper_model", "Case", "run_case"]
TYPES = ["Dataset", "FRF", "Identified", "ModalConversion", "DatasetFit", "FitResult", "StateSpaceModel",
         "ModalModel", "Controller", "LinearController", "LoopMetrics", "CaseResult"]
ERRORS = ["WorkbenchError", "ConfigError", "DatasetError", "ModelError", "IdentificationError", "ModalError",
          "FitError", "ControllerError"]


def test_all_is_explicit_and_complete():
    assert sorted(wb.__all__) == sorted(PIPELINE + TYPES + ERRORS)
    assert len(set(wb.__all__)) == len(wb.__all__)
    for name in wb.__all__:
        assert hasattr(wb, name), name


def test_names_are_the_modules_objects():
    from workbench.analysis import loop_metrics
    from workbench.data import load_dataset, save_dataset
    from workbench.designs import design
    from workbench.experiment import ExperimentConfig, run_experiment
    from workbench.fit.dataset import fit_dataset
    from workbench.fit.files import load_model, save_model
    from workbench.frf import estimate_frf
    from workbench.identify import identify_ort
    from workbench.interop import from_control, to_control
    from workbench.modal import to_modal
    from workbench.stage import Stage

    assert wb.Stage is Stage and wb.run_experiment is run_experiment and wb.ExperimentConfig is ExperimentConfig
    assert wb.load_dataset is load_dataset and wb.save_dataset is save_dataset
    assert wb.estimate_frf is estimate_frf and wb.identify_ort is identify_ort and wb.to_modal is to_modal
    assert wb.fit_dataset is fit_dataset and wb.load_model is load_model and wb.save_model is save_model
    assert wb.design is design and wb.loop_metrics is loop_metrics
    assert wb.to_control is to_control and wb.from_control is from_control
    for name in ERRORS:
        assert issubclass(getattr(wb, name), wb.WorkbenchError)


def test_fit_and_identify_are_the_subpackages():
    """``wb.fit`` / ``wb.identify`` are the packages, so their submodules import after the front door."""
    import subprocess
    import sys
    import types

    code = ("import workbench as wb\nimport workbench.fit.start\nimport workbench.identify._core\n"
            "from workbench.fit import structure\n"
            "assert wb.fit.start is workbench.fit.start and wb.fit.structure is structure\n"
            "assert wb.identify._core is workbench.identify._core\n")
    subprocess.run([sys.executable, "-c", code], check=True)   # a fresh interpreter: nothing imported before
    import workbench.fit.start

    assert isinstance(wb.fit, types.ModuleType) and wb.fit.__name__ == "workbench.fit"
    assert isinstance(wb.identify, types.ModuleType) and wb.identify.__name__ == "workbench.identify"
    assert wb.fit.start is workbench.fit.start


def test_calling_the_packages_is_deprecated(monkeypatch):
    calls = []
    monkeypatch.setattr(wb.fit, "__deprecated_call__", (lambda *a, **k: calls.append((a, k)) or "fitted",
                                                        wb.fit.__deprecated_call__[1]))
    with pytest.warns(DeprecationWarning, match=r"workbench.fit\(...\) is deprecated: call workbench.fit_dataset"):
        assert wb.fit("data.npz", order=16) == "fitted"
    assert calls == [(("data.npz",), {"order": 16})]
    assert wb.identify.__deprecated_call__[0] is wb.identify_ort
    with pytest.warns(DeprecationWarning, match="call workbench.identify_ort"), pytest.raises(wb.WorkbenchError):
        wb.identify(42)


def test_model_files_and_designs_through_the_front_door(tmp_path):
    model = wb.paper_model()
    path = wb.save_model(tmp_path / "paper.npz", model)
    back = wb.load_model(path)
    assert isinstance(back, wb.ModalModel) and back.mode_names == model.mode_names
    ss = model.to_statespace()
    assert isinstance(wb.load_model(wb.save_model(tmp_path / "ss.npz", ss)), wb.StateSpaceModel)
    with pytest.raises(wb.ModelError, match="model: expected a FitResult, ModalModel or StateSpaceModel"):
        wb.save_model(tmp_path / "x.npz", 42)
    K = wb.design("baseline", back, bandwidth_hz=40.0)
    assert isinstance(K, wb.LinearController) and isinstance(K, wb.Controller)
    assert wb.loop_metrics(wb.Stage(), K, 1 / K.dt).stable
    back_k = wb.from_control(wb.to_control(K))
    assert back_k.name == K.name and back_k.n_states == K.n_states


def _readme_python() -> str:
    blocks = re.findall(r"^```python\n(.*?)^```", README.read_text(), flags=re.S | re.M)
    assert len(blocks) == 1, "README.md: expected one ```python block (the front-door example)"
    return blocks[0]


def test_readme_example_uses_only_the_front_door():
    code = _readme_python()
    imports = [line.strip() for line in code.splitlines() if re.match(r"\s*(import|from)\s", line)]
    assert imports == ["import workbench as wb"], imports


def test_readme_example_runs(tmp_path, monkeypatch, capsys):
    monkeypatch.chdir(tmp_path)
    namespace: dict = {"__name__": "readme"}
    exec(compile(_readme_python(), str(README), "exec"), namespace)
    fitted, metrics = namespace["fitted"], namespace["metrics"]
    assert isinstance(fitted, wb.DatasetFit) and fitted.result.converged
    assert fitted.identified.order == 16
    assert (tmp_path / "fitted.npz").is_file()
    assert metrics.stable and metrics.S_peak_db < 7.0
    assert "[" in capsys.readouterr().out
