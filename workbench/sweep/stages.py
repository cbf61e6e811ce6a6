"""A scenario's objects: its stages, its experiment settings, its design; the checks that need them.

A scenario's resolved parameters (:mod:`~workbench.sweep.spec`) become the stage of the
experiment and the true stage of the validation (:func:`build_stages`: they differ by what
``after_fit`` names), the :class:`~workbench.experiment.ExperimentConfig`
(:func:`experiment_config`) and the design module
(:func:`design_path`). :func:`check_scenario` builds them before anything runs, so a scenario
that cannot run is an error of the file.
"""

from __future__ import annotations

import os
from collections.abc import Mapping
from pathlib import Path
from typing import Any

from ..effects import ActuatorLowpass, Effect, InputDelay, ModeShift, Payload, parse_effect
from ..errors import ConfigError, WorkbenchError
from ..experiment import ExperimentConfig
from ..stage import Stage
from .schema import AFTER_FIT, ScenarioError, config_of_table

__all__ = ["build_stages", "design_path", "experiment_config", "check_scenario"]


def design_path(design: str, root: os.PathLike | str | None) -> str:
    """The design a scenario names: a built-in name as it is, a script path resolved against ``root``."""
    from ..designs import BUILTIN

    key = design.strip().replace("-", "_").replace(" ", "_")
    if key in BUILTIN:
        return key
    p = Path(design)
    if not p.is_absolute() and root is not None:
        p = Path(root) / p
    return str(p)


def experiment_config(params: Mapping[str, Any]) -> ExperimentConfig:
    """The :class:`~workbench.experiment.ExperimentConfig` of a scenario."""
    return config_of_table(params["experiment"])


def build_stages(params: Mapping[str, Any]) -> tuple[Stage, Stage]:
    """The scenario's stage in the experiment and the true stage of the validation (they differ
    by what ``after_fit`` names: those act on the second only)."""
    model = Stage().model
    mode_names = tuple(model.mode_names or ())
    names = [mode_names[i] for i in model.indices("flexible")]
    unknown = sorted(set(params["modes"]) - set(names))
    if unknown:
        raise ConfigError(f"modes: unknown flexible mode {unknown[0]!r}; expected one of {', '.join(names)}")
    parts: dict[str, list[Effect]] = {k: [] for k in AFTER_FIT}
    parts["effects"] = [parse_effect(t) for t in params["effects"]]
    if params["hidden_effect"]:
        parts["hidden_effect"].append(parse_effect(params["hidden_effect"]))
    if params["payload"] != 1.0:
        parts["payload"].append(Payload(params["payload"]))
    if params["delay_s"] > 0:
        parts["delay_s"].append(InputDelay(params["delay_s"]))
    if params["lowpass_hz"] > 0:
        parts["lowpass_hz"].append(ActuatorLowpass(params["lowpass_hz"]))
    for i, name in enumerate(names):
        own = params["modes"].get(name, {})
        fscale = params["frequency_scale"] * own.get("frequency_scale", 1.0)
        dscale = params["damping_scale"] * own.get("damping_scale", 1.0)
        if fscale != 1.0 or dscale != 1.0:
            parts["drift"].append(ModeShift(i, frequency_scale=fscale, damping_scale=dscale))
    later = set(params["after_fit"])
    seen = [e for k in AFTER_FIT if k not in later for e in parts[k]]
    unseen = [e for k in AFTER_FIT if k in later for e in parts[k]]
    stage = Stage(effects=tuple(seen))
    return stage, (stage.with_effects(*unseen) if unseen else stage)


#: The base keys that make the stages (an error of :func:`build_stages` names the axes among them).
STAGE_KEYS = ("effects", "hidden_effect", "payload", "frequency_scale", "damping_scale", "modes", "delay_s",
              "lowpass_hz", "after_fit")


def where(combo: Mapping[str, Any], *heads: str) -> str:
    """The key an error of one scenario names: the axes among ``heads`` that made the scenario
    (with the scenario's values), or the base key when no axis touches them."""
    swept = [a for a in combo if a.split(".")[0] in heads]
    if not swept:
        return f"base.{heads[0]}"
    return ", ".join(f"axes.{a}" for a in swept) + " (scenario " + ", ".join(
        f"{k}={v!r}" for k, v in combo.items()) + ")"


def check_scenario(params: Mapping[str, Any], combo: Mapping[str, Any], root: os.PathLike | str | None,
                   designs: dict[str, WorkbenchError | None]) -> None:
    """Everything about one scenario that can be checked without running it: its stages, its
    loops, its design (loaded once per name into ``designs``); an error names the axes that made
    the scenario (or the base key when no axis touches it)."""
    try:
        stage, _ = build_stages(params)
    except WorkbenchError as exc:
        raise ScenarioError(f"{where(combo, *STAGE_KEYS)}: {exc}") from exc
    loops = [a for a in params["validation"]["crossover_axes"] if a not in stage.output_names]
    if loops:
        raise ScenarioError(f"{where(combo, 'validation')}: crossover_axes: expected loops among "
                            f"{', '.join(stage.output_names)}, got {loops[0]!r}")
    d = params["design"]
    if d not in designs:
        from ..designs import load_design

        try:
            load_design(design_path(d, root))
            designs[d] = None
        except WorkbenchError as exc:
            designs[d] = exc
    if designs[d] is not None:
        raise ScenarioError(f"{where(combo, 'design')}: expected a built-in design (baseline, pole_placement, "
                            f"mpc_modal) or a design script defining design(model, **targets), got {d!r} "
                            f"({designs[d]})")
