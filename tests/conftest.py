"""Shared test fixtures.

The default closed-loop experiment (``run_experiment(rng=0)``) and the model fitted to it
(the ``workbench fit`` pipeline) are made once per test run: once per process, and, under
pytest-xdist, once for all workers (the first worker to need the fit writes it to the run's
shared temporary directory, under a file lock; the others read that model file).
"""

from __future__ import annotations

import contextlib
import warnings
from collections.abc import Iterator
from pathlib import Path

import pytest


@contextlib.contextmanager
def no_unexpected_warnings(*expected: type[Warning]) -> Iterator[list[warnings.WarningMessage]]:
    """Record every warning inside the block and fail on any that is not one of ``expected``
    (the recorded list is returned for further checks)."""
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        yield caught
    unexpected = [w for w in caught if not issubclass(w.category, expected or ())]
    assert not unexpected, "unexpected warnings:\n" + "\n".join(
        f"  {w.category.__name__}: {w.message} ({Path(w.filename).name}:{w.lineno})" for w in unexpected)


#: The test files by their cost, the dearest first (the sweeps, the fits, the demo, the gap statistics;
#: update it from ``pytest --durations=0`` when a file's cost changes). ``make test`` hands whole
#: files to its workers in this order (``--dist loadfile --no-loadscope-reorder``; xdist's own
#: order is by the number of tests, which starts the 98 quick tests of test_data.py first and a
#: four-test gap file last): the long files start first and the short ones fill the gaps, so the
#: run ends at about the total over the workers. Files not listed and the doctests run after them.
COST_ORDER: tuple[str, ...] = (
    "test_sweep.py", "test_fit.py", "test_demo_regression.py", "test_sml.py", "test_gap_mixed.py",
    "test_own_data.py", "test_gap.py", "test_identify_real.py", "test_gap_linear.py", "test_designs.py",
    "test_classical.py", "test_frontdoor.py", "test_frf_cli.py", "test_real_records.py", "test_mpc.py",
    "test_gap_physics.py", "test_case.py",
    "test_identify_full_multisine.py", "test_identify.py", "test_validate.py", "test_analysis.py", "test_report.py",
    "test_identify_order.py", "test_frf.py", "test_specification.py", "test_frf_snr.py", "test_modal.py",
    "test_export.py", "test_stage.py", "test_interop.py", "test_controllers.py", "test_cli.py", "test_bench_fit.py",
    "test_experiment.py",
)


#: What ``make quick`` leaves to ``make test``: the tests of more than a few CPU seconds (from
#: ``pytest --durations=60 -m "not slow"``; update it when a test's cost changes), marked ``slow``
#: here beside those that carry the mark themselves. Per file: test functions (every parameter
#: set), and fixtures whose every user is slow (a module fixture is paid by its first user).
SLOW_TESTS: dict[str, tuple[str, ...]] = {
    "test_sweep.py": ("test_bandwidth_regression_keeps_crossover_and_sensitivity",
                      "test_killed_sweep_resumes_to_the_uninterrupted_results",
                      "test_dask_local_gives_the_same_results_as_the_pool",
                      "test_a_lower_bandwidth_fails_the_regression_naming_the_scenario",
                      "test_an_edited_file_reruns_only_what_changed"),
    "test_case.py": ("test_a_sweep_scenario_is_a_case",),
    "test_gap.py": ("test_two_effects_one_after_the_other_with_json_augmented_model_and_plots",
                    "test_report_section_renders"),
    "test_identify_real.py": ("test_simulated_structures_stable_accurate_and_predictive",
                              "test_cli_identify_json_reports_the_simulation_vaf",
                              "test_robot_arm_full_record_stable_low_order_high_vaf",
                              "test_robot_arm_first_half_predicts_the_second"),
    "test_gap_physics.py": ("test_final_check_passes_the_true_plant_and_names_an_output_side_error",
                            "test_a_hard_case_outside_the_library",
                            "test_distortion_on_the_bins_above_a_full_multisine"),
    "test_fit.py": ("test_full_pipeline_on_default_experiment",
                    "test_fit_section_and_figures",
                    "test_refinement_on_noisy_frf_and_solvers_agree",
                    "test_noise_and_force_disturbance",
                    "test_other_experiment_settings",
                    "test_default_start_works_on_the_default_experiment_with_noise",
                    "test_whole_pipeline_on_other_experiment_settings",
                    "test_non_convergence_is_reported"),
    "test_frontdoor.py": ("test_readme_example_runs",),
    "test_sml.py": ("test_self_check_rejects_a_hidden_extra_mode",
                    "test_cli_reports_the_self_check",
                    "test_default_experiment_keeps_its_accuracy",
                    "test_fit_modal_and_fit_dataset_refine_by_sml_on_request",
                    "test_self_check_rejects_a_hidden_actuator_lowpass"),
    "test_own_data.py": ("test_validate_check_fails_on_a_true_plant_where_the_target_cannot_be_met",
                         "test_design_on_the_fitted_model_meets_its_targets_on_the_true_plant",
                         "test_readme_own_data_path_in_five_commands",
                         "test_paper_stage_with_a_fractional_input_delay_fitted_with_fit_delay",
                         "test_structure_switches_on_the_command_line"),
    "test_designs.py": ("test_scripts_and_cli_run",
                        "test_shipped_design_runs_as_a_module",
                        "test_pole_placement_scans_better_than_the_baseline"),
    "test_real_records.py": ("test_realizations_of_one_period_each_are_experiments_of_one_input",),
    "test_frf_cli.py": ("test_import_fit_design_validate_on_a_measured_frf",),
    "test_mpc.py": ("test_design_script_is_the_shipped_design_and_runs",),
    "test_classical.py": ("test_example_script_writes_the_design_out",
                          "test_cli_design_check_and_validate"),
    "test_validate.py": ("test_explicit_pattern_on_the_stage_with_an_extra_1400_hz_mode",
                         "test_validate_on_the_stage_with_scan_options",
                         "test_design_warns_when_its_model_predicts_the_target_missed"),
    "test_analysis.py": ("test_control_report_section",
                         "test_loop_margins_match_python_control"),
    "test_modal.py": ("test_superposition_figure_and_report_section",),
    "test_excitation_files.py": ("test_files_played_as_the_rig_give_the_built_in_experiment",),
    "test_identify_full_multisine.py": ("test_default_raw_estimate_on_a_full_multisine_at_realistic_noise",
                                        "test_noise_free_periodic_data_are_unchanged_by_compensation"),
    "test_report.py": ("test_report_in_a_browser",),
    "test_specification.py": ("test_check_targets_against_the_loop_computed_here",),
    "test_frf.py": ("test_linear_effects_leave_detection_lines_at_noise_floor",),
    "test_identify.py": ("test_white_excitation_frf_above_the_rigid_band",),
    "test_frf_snr.py": ("test_bode_grid_shades_the_low_snr_band",),
    "test_experiment.py": ("test_predicted_output_rms_matches_simulation",),
}
SLOW_FIXTURES: dict[str, tuple[str, ...]] = {
    "test_sweep.py": ("regression",
                      "tiny"),
    "test_fit.py": ("default_data",),
    "test_sml.py": ("data_a",
                    "data_b"),
    "test_designs.py": ("fitted",
                        "baseline_edge"),
    "test_mpc.py": ("mpc",),
    "test_classical.py": ("searched",),
    "test_validate.py": ("designed",),
    "test_identify_order.py": ("draws",),
    "test_real_records.py": ("gvt_chain",
                             "gvt_cubic_chain"),
}


def _is_slow(item) -> bool:
    name = item.path.name
    function = getattr(item, "originalname", None) or item.name.split("[")[0]
    return function in SLOW_TESTS.get(name, ()) or bool(set(SLOW_FIXTURES.get(name, ())) & set(item.fixturenames))


def pytest_collection_modifyitems(config, items) -> None:
    for item in items:
        if _is_slow(item):
            item.add_marker(pytest.mark.slow)
    rank = {name: i for i, name in enumerate(COST_ORDER)}
    items.sort(key=lambda item: rank.get(item.path.name, len(rank)))   # a stable sort: the order within a file stays


def _shared_dir(tmp_path_factory, worker_id: str) -> Path:
    """A directory of this test run that every xdist worker sees (the run's own under xdist,
    this process's otherwise: never one left by an earlier run)."""
    base = tmp_path_factory.getbasetemp()
    return base.parent if worker_id != "master" else base


@pytest.fixture(scope="session")
def worker_id(request) -> str:
    """The xdist worker's id, ``"master"`` without xdist (as pytest-xdist's own fixture)."""
    return getattr(request.config, "workerinput", {}).get("workerid", "master")


@pytest.fixture(scope="session")
def default_fit(tmp_path_factory, worker_id) -> tuple:
    """``(model, path)``: the modal model fitted by ``fit_dataset(run_experiment(rng=0))`` and its
    model file. The fit must converge without a warning."""
    from filelock import FileLock

    from workbench.experiment import run_experiment
    from workbench.fit import fit_dataset, load_fitted_model, save_fitted_model

    path = _shared_dir(tmp_path_factory, worker_id) / "default_fit.npz"
    with FileLock(str(path) + ".lock"):
        if not path.is_file():
            with no_unexpected_warnings():
                res = fit_dataset(run_experiment(rng=0)).result
            assert res.converged, [r.status for r in res.reports]
            save_fitted_model(path, res)
    return load_fitted_model(path), path


@pytest.fixture
def robot_arm_csv() -> Path:
    """The DaISy robot-arm CSV (``../shared/data`` beside the project root, or
    ``$WORKBENCH_ROBOT_ARM_CSV``); the test is skipped, saying where it looked, if it is absent."""
    from bench.datasets import ROBOT_ARM_ENV, robot_arm_csv

    path = robot_arm_csv()
    if not path.is_file():
        pytest.skip(f"DaISy robot-arm data not present at {path} (set {ROBOT_ARM_ENV} to its path)")
    return path
