"""Scenario files: the schema, its checks, the expansion into scenarios and their stable ids.

A scenario file (TOML, ``docs/scenarios.md``) has three tables: ``[sweep]`` (how the axes are
combined), ``[base]`` (the parameters every scenario starts from) and ``[axes]`` (the
parameters to sweep, each a list of values). :func:`load_spec` reads and checks the whole
file before anything runs; every error is a :class:`ScenarioError` naming the key.

A scenario is the base with one value of each axis; its parameters are *resolved* (every
default filled in, numbers of one type), and its id is the first 12 hex digits of the SHA-256
of their canonical JSON (:func:`scenario_id`): the same parameters give the same id in any
file, so an edited file reruns only the scenarios whose parameters changed.

Examples
--------
>>> spec = parse_spec({"base": {"design": "baseline", "targets": {"crossover_hz": 60.0}},
...                    "axes": {"payload": [1.0, 0.8], "delay_s": [0.0, 5e-5]}}, name="demo")
>>> len(spec.scenarios), spec.axis_names
(4, ('payload', 'delay_s'))
>>> spec.scenarios[1].swept
{'payload': 1.0, 'delay_s': 5e-05}
>>> parse_spec({"base": {"payload": "heavy"}})
Traceback (most recent call last):
...
workbench.sweep.spec.ScenarioError: base.payload: expected a number > 0, got 'heavy'
"""

from __future__ import annotations

import copy
import hashlib
import itertools
import json
import os
import tomllib
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from ..effects import ActuatorLowpass, InputDelay, ModeShift, Payload, parse_effect
from ..errors import ConfigError, WorkbenchError
from ..experiment import ExperimentConfig
from ..stage import Stage

__all__ = ["ScenarioError", "Scenario", "SweepSpec", "load_spec", "parse_spec", "scenario_id", "canonical_json",
           "build_stages", "experiment_config", "design_path", "SWEEP_KEYS", "BASE_KEYS", "EXPERIMENT_KEYS",
           "FIT_KEYS", "VALIDATION_KEYS", "MODE_KEYS", "SAMPLINGS", "AFTER_FIT"]


class ScenarioError(ConfigError):
    """A scenario file is not valid: the message names the key, what was expected and what was found."""


SAMPLINGS = ("grid", "zip", "random")

#: ``[sweep]`` keys: (type, default, meaning).
SWEEP_KEYS: dict[str, tuple[str, Any, str]] = {
    "name": ("str", "the file's stem", "name of the sweep (report title)"),
    "description": ("str", "", "what the sweep asks (report text)"),
    "sampling": ("str", "grid", "how the axes combine: grid (every combination), zip (the i-th values "
                 "together; equal lengths) or random (samples draws, seeded)"),
    "samples": ("int", 16, "number of scenarios drawn with sampling = random"),
    "seed": ("int", 0, "seed of the random sampling (not of the experiments: base.seed)"),
    "map": ("list of str", "the first two numeric axes", "the two axes of the pass/fail map"),
}

#: ``[base]`` keys (each also an axis): (type, default, meaning).
BASE_KEYS: dict[str, tuple[str, Any, str]] = {
    "seed": ("int", 0, "seed of the experiment (noise, disturbance, multisine phases)"),
    "effects": ("list of str", [], "stage effects in effect text (workbench experiment --effect), "
                "on the stage in the experiment and the validation"),
    "hidden_effect": ("str", "", "one more stage effect in effect text, e.g. a model-reality gap "
                      "(\"\" for none); sweep it to compare gaps"),
    "payload": ("float", 1.0, "scale of the rigid-mode b rows (Payload effect; 0.8: 25 % heavier)"),
    "frequency_scale": ("float", 1.0, "factor on every flexible mode's frequency (ModeShift)"),
    "damping_scale": ("float", 1.0, "factor on every flexible mode's damping ratio (ModeShift)"),
    "modes": ("table", {}, "per flexible mode (by name, e.g. m1): frequency_scale, damping_scale "
              "(on top of the global factors)"),
    "after_fit": ("list of str", [], "what changes after the identification: these act on the validation "
                  "stage only, the fitted model never sees them (any of " + ", ".join(
                      ("effects", "hidden_effect", "payload", "drift", "delay_s", "lowpass_hz")) + "; drift: "
                  "frequency_scale, damping_scale and modes)"),
    "delay_s": ("float", 0.0, "input delay of the stage in seconds (InputDelay, on top of effects)"),
    "lowpass_hz": ("float", 0.0, "first-order actuator low-pass cut-off in Hz (0: none)"),
    "design": ("str", "pole_placement", "the design: baseline, pole_placement, mpc_modal or a design "
               "script (.py, relative to the scenario file)"),
    "targets": ("table", {}, "design targets passed to design(model, **targets) (fs: the experiment's)"),
    "experiment": ("table", {}, "closed-loop experiment settings (ExperimentConfig)"),
    "fit": ("table", {}, "identify -> modal -> fit settings"),
    "validation": ("table", {}, "what the loop on the true stage must meet"),
}

#: ``[base.experiment]`` keys: (type, default, meaning); defaults are ExperimentConfig's.
_EXP_DEFAULT = ExperimentConfig()
EXPERIMENT_KEYS: dict[str, tuple[str, Any, str]] = {
    "fs": ("float", _EXP_DEFAULT.fs, "sample rate in Hz (also the controller's)"),
    "period": ("int", _EXP_DEFAULT.period, "samples per period"),
    "n_periods": ("int", _EXP_DEFAULT.n_periods, "periods per experiment, the transient ones included"),
    "n_transient": ("int", _EXP_DEFAULT.n_transient, "leading periods dropped as transient"),
    "band": ("list of float", list(_EXP_DEFAULT.band), "excited band [f_lo, f_hi] in Hz"),
    "grid": ("str", _EXP_DEFAULT.grid, "line grid: random-odd, odd or full"),
    "group": ("int", _EXP_DEFAULT.group, "random-odd group size"),
    "entry": ("str", _EXP_DEFAULT.entry, "excitation entry: input, reference or both"),
    "amplitude": ("float", _EXP_DEFAULT.amplitude, "rms of each excitation channel"),
    "shaping": ("bool", _EXP_DEFAULT.shaping, "shape the lines with the inverse closed-loop gain"),
    "max_ratio": ("float", _EXP_DEFAULT.max_ratio, "largest ratio between shaped line amplitudes"),
    "pattern": ("str", _EXP_DEFAULT.pattern, "phase rotation across experiments: dft or hadamard"),
    "bandwidth_hz": ("float", _EXP_DEFAULT.bandwidth_hz, "crossover of the baseline loop of the experiment"),
    "noise": ("float", _EXP_DEFAULT.noise, "measurement noise as a fraction of each output's rms"),
}

#: ``[base.fit]`` keys.
FIT_KEYS: dict[str, tuple[str, Any, str]] = {
    "fit_delay": ("bool", True, "fit one input delay common to all inputs"),
    "refine": ("str", "auto", "refinement: auto, sml or frf (workbench.fit.fit_dataset)"),
    "order": ("int", 0, "subspace order (0: the automatic choice)"),
}

#: ``[base.validation]`` keys; ``None`` defaults take the design's own specification.
VALIDATION_KEYS: dict[str, tuple[str, Any, str]] = {
    "crossover_hz": ("float", None, "lowest crossover (Hz) the loops crossover_axes must keep "
                     "(default: the design's own target)"),
    "crossover_tolerance": ("float", None, "relative tolerance of crossover_hz (default: the design's, 0.05)"),
    "crossover_axes": ("list of str", [], "loops the crossover target covers (default: all)"),
    "s_max_db": ("float", None, "||S||inf limit in dB, stability included (default: the design's)"),
    "flexible_damping": ("float", None, "least closed-loop damping in the flexible bands (default: the design's; "
                         "0: not checked)"),
    "robust_shift": ("float", None, "flexible frequencies x (1 +/- robust_shift) must stay stable within "
                     "robust_s_max_db (default: the design's; 0: not checked)"),
    "robust_s_max_db": ("float", None, "||S||inf limit of the shifted loops (default: the design's)"),
    "band_margin": ("float", 0.2, "relative half-width of the damping band around each flexible mode"),
}

#: ``[base.modes.<name>]`` keys.
MODE_KEYS: dict[str, tuple[str, Any, str]] = {
    "frequency_scale": ("float", 1.0, "factor on this mode's frequency"),
    "damping_scale": ("float", 1.0, "factor on this mode's damping ratio"),
}

_TABLES = {"experiment": EXPERIMENT_KEYS, "fit": FIT_KEYS, "validation": VALIDATION_KEYS}
AFTER_FIT = ("effects", "hidden_effect", "payload", "drift", "delay_s", "lowpass_hz")
_CHOICES = {"experiment.grid": ("random-odd", "odd", "full"),
            "experiment.entry": ("input", "reference", "both"), "experiment.pattern": ("dft", "hadamard"),
            "fit.refine": ("auto", "sml", "frf")}
_POSITIVE = {"payload", "frequency_scale", "damping_scale", "experiment.fs", "experiment.amplitude",
             "experiment.bandwidth_hz", "validation.crossover_hz", "validation.band_margin"}
_NON_NEGATIVE = {"delay_s", "lowpass_hz", "seed", "experiment.noise", "fit.order", "validation.crossover_tolerance",
                 "validation.flexible_damping", "validation.robust_shift"}


@dataclass(frozen=True)
class Scenario:
    """One scenario: its id, its resolved parameters and the values of the swept axes."""

    id: str
    params: dict
    swept: dict


@dataclass(frozen=True)
class SweepSpec:
    """A checked scenario file: its settings, the axes and the expanded scenarios."""

    name: str
    description: str
    sampling: str
    path: Path | None
    base: dict
    axes: dict             # axis path -> list of values (or {"min", "max", "log"} for random)
    scenarios: tuple[Scenario, ...]
    map_axes: tuple[str, ...] = ()
    seed: int = 0

    @property
    def axis_names(self) -> tuple[str, ...]:
        """The swept parameters, in file order (dotted paths, e.g. ``modes.m1.frequency_scale``)."""
        return tuple(self.axes)

    @property
    def root(self) -> Path:
        """The folder design scripts are resolved against (the file's, else the working directory)."""
        return self.path.parent if self.path is not None else Path.cwd()

    @property
    def ids(self) -> tuple[str, ...]:
        return tuple(s.id for s in self.scenarios)


# -- canonical form and ids ---------------------------------------------------------------------
def canonical_json(value) -> str:
    """JSON with sorted keys and no spaces: the form the id is the hash of."""
    return json.dumps(value, sort_keys=True, separators=(",", ":"), allow_nan=False)


def scenario_id(params: Mapping) -> str:
    """First 12 hex digits of the SHA-256 of the canonical JSON of ``params``.

    Examples
    --------
    >>> scenario_id({"payload": 1.0}) == scenario_id({"payload": 1.0})
    True
    >>> scenario_id({"payload": 1.0}) != scenario_id({"payload": 0.8})
    True
    """
    return hashlib.sha256(canonical_json(params).encode("utf-8")).hexdigest()[:12]


# -- value checks -------------------------------------------------------------------------------
def _fail(key: str, expected: str, got) -> ScenarioError:
    return ScenarioError(f"{key}: expected {expected}, got {got!r}")


def _number(v) -> bool:
    return isinstance(v, (int, float)) and not isinstance(v, bool) and np.isfinite(v)


def _coerce(path: str, kind: str, value, key: str):
    """``value`` checked against ``kind`` and converted (ints to floats for float keys)."""
    if kind == "float":
        low = ("> 0" if path in _POSITIVE else ">= 0" if path in _NON_NEGATIVE else "")
        if not _number(value):
            raise _fail(key, "a number" + (f" {low}" if low else ""), value)
        v = float(value)
        if (path in _POSITIVE and not v > 0) or (path in _NON_NEGATIVE and v < 0):
            raise _fail(key, f"a number {low}", value)
        return v
    if kind == "int":
        if isinstance(value, bool) or not isinstance(value, int):
            raise _fail(key, "an integer" + (" >= 0" if path in _NON_NEGATIVE else ""), value)
        if path in _NON_NEGATIVE and value < 0:
            raise _fail(key, "an integer >= 0", value)
        return int(value)
    if kind == "bool":
        if not isinstance(value, bool):
            raise _fail(key, "true or false", value)
        return value
    if kind == "str":
        if not isinstance(value, str):
            raise _fail(key, "a string", value)
        choices = _CHOICES.get(path)
        if choices and value not in choices:
            raise _fail(key, "one of " + ", ".join(choices), value)
        return value
    if kind == "list of str":
        if not isinstance(value, list) or not all(isinstance(v, str) for v in value):
            raise _fail(key, "a list of strings", value)
        return list(value)
    if kind == "list of float":
        if not isinstance(value, list) or not all(_number(v) for v in value):
            raise _fail(key, "a list of numbers", value)
        return [float(v) for v in value]
    raise AssertionError(kind)   # pragma: no cover


def _target_value(value, key: str):
    """A design target: a number, string, bool, a list of numbers or a list of tables of numbers
    and strings (``variants = [{name = "heavy", payload = 0.8}]``, the robust design's model
    variants, checked by the design), as given (an integer stays one: a design may need it;
    ``150`` and ``150.0`` are two values here)."""
    if isinstance(value, bool) or isinstance(value, str) or _number(value):
        return value
    if isinstance(value, list) and all(_number(v) and not isinstance(v, bool) for v in value):
        return list(value)
    if isinstance(value, list) and all(isinstance(v, dict) and all(
            isinstance(x, str) or (_number(x) and not isinstance(x, bool)) for x in v.values()) for v in value):
        return [dict(v) for v in value]
    raise _fail(key, "a number, a string, true/false, a list of numbers or a list of tables", value)


def _normalize(params: dict) -> dict:
    """``params`` with the per-mode factors that change nothing (both 1) left out, so that a
    scenario has one resolved form (and one id)."""
    params["modes"] = {m: v for m, v in sorted(params["modes"].items())
                       if v.get("frequency_scale", 1.0) != 1.0 or v.get("damping_scale", 1.0) != 1.0}
    return params


def _unknown(key: str, got: str, valid) -> ScenarioError:
    return ScenarioError(f"{key}: unknown key {got!r}; expected one of {', '.join(valid)}")


def _table(value, key: str) -> dict:
    if not isinstance(value, Mapping):
        raise _fail(key, "a table", value)
    return dict(value)


# -- the base -------------------------------------------------------------------------------------
def _defaults() -> dict:
    out = {}
    for k, (_, default, _) in BASE_KEYS.items():
        out[k] = copy.deepcopy(default)
    out["experiment"] = {k: copy.deepcopy(d) for k, (_, d, _) in EXPERIMENT_KEYS.items()}
    out["fit"] = {k: d for k, (_, d, _) in FIT_KEYS.items()}
    out["validation"] = {k: copy.deepcopy(d) for k, (_, d, _) in VALIDATION_KEYS.items()}
    return out


def _set(params: dict, path: str, value, key: str) -> None:
    """Check ``value`` for the parameter ``path`` (dotted) and set it in ``params``."""
    parts = path.split(".")
    head = parts[0]
    if head not in BASE_KEYS:
        raise _unknown(_parent(key, len(parts)), head, BASE_KEYS)
    if len(parts) == 1:
        kind = BASE_KEYS[head][0]
        if kind == "table":
            raise _fail(key, f"a table of {head} settings", value)
        params[head] = _coerce(path, kind, value, key)
        if head == "after_fit":
            bad = [v for v in params[head] if v not in AFTER_FIT]
            if bad:
                raise _fail(key, "a list of " + ", ".join(AFTER_FIT), bad[0])
        if head in ("effects", "hidden_effect"):
            texts = params[head] if head == "effects" else [params[head]] if params[head] else []
            for i, text in enumerate(texts):
                try:
                    parse_effect(text)
                except WorkbenchError as exc:
                    raise ScenarioError(f"{key}{f'[{i}]' if head == 'effects' else ''}: {exc}") from exc
        return
    if head == "targets":
        if len(parts) != 2:
            raise _fail(key, "a design target (targets.NAME)", value)
        params["targets"][parts[1]] = _target_value(value, key)
        return
    if head == "modes":
        if len(parts) != 3:
            raise _fail(key, "modes.<mode>.<frequency_scale|damping_scale>", value)
        if parts[2] not in MODE_KEYS:
            raise _unknown(_parent(key, 1), parts[2], MODE_KEYS)
        mode = params["modes"].setdefault(parts[1], {k: d for k, (_, d, _) in MODE_KEYS.items()})
        mode[parts[2]] = _coerce("frequency_scale", "float", value, key)
        return
    if head in _TABLES:
        keys = _TABLES[head]
        if len(parts) != 2:
            raise _fail(key, f"a value of {head}.<key>", value)
        if parts[1] not in keys:
            raise _unknown(_parent(key, 1), parts[1], keys)
        kind = keys[parts[1]][0]
        params[head][parts[1]] = _coerce(path, kind, value, key)
        return
    raise _fail(_parent(key, len(parts) - 1), f"a value ({BASE_KEYS[head][0]}), not a table", {parts[1]: "..."})


def _parent(key: str, levels: int) -> str:
    """``key`` without its last ``levels`` dotted parts (the table that holds them); ``key`` when empty."""
    parts = key.split(".")
    parent = ".".join(parts[: len(parts) - levels])
    return parent or key


def _flatten(table: Mapping, prefix: str = "", *, stop=None) -> list[tuple[str, Any]]:
    """``{"a": {"b": 1}}`` -> ``[("a.b", 1)]``; ``stop(path, value)`` keeps a table whole."""
    out = []
    for k, v in table.items():
        path = f"{prefix}.{k}" if prefix else str(k)
        if isinstance(v, Mapping) and not (stop and stop(path, v)):
            if not v:
                out.append((path, v))
            out += _flatten(v, path, stop=stop)
        else:
            out.append((path, v))
    return out


def _base(raw) -> dict:
    base = _defaults()
    table = _table(raw, "base")
    for k in table:
        if str(k).split(".")[0] not in BASE_KEYS:
            raise _unknown("base", k, BASE_KEYS)
    for path, value in _flatten(table):
        if isinstance(value, Mapping):   # an empty table
            if path.split(".")[0] in ("targets", "experiment", "fit", "validation", "modes") and "." not in path:
                continue
            raise _fail(f"base.{path}", "a value", value)
        _set(base, path, value, f"base.{path}")
    return _normalize(base)


# -- axes -------------------------------------------------------------------------------------------
def _is_range(value) -> bool:
    return isinstance(value, Mapping) and set(value) <= {"min", "max", "log"} and {"min", "max"} <= set(value)


def _axes(raw, sampling: str) -> dict:
    table = _table(raw, "axes")
    axes = {}
    for k in table:
        if str(k).split(".")[0] not in BASE_KEYS:
            raise _unknown("axes", k, BASE_KEYS)
    probe = _defaults()
    for path, values in _flatten(table, stop=lambda p, v: _is_range(v)):
        key = f"axes.{path}"
        if _is_range(values):
            if sampling != "random":
                raise _fail(key, "a list of values (a {min, max} range needs sampling = \"random\")", values)
            lo, hi, log = values["min"], values["max"], values.get("log", False)
            if not (_number(lo) and _number(hi) and lo < hi) or not isinstance(log, bool) or (log and lo <= 0):
                raise _fail(key, "{min, max[, log]} with min < max (min > 0 with log = true)", values)
            _set(copy.deepcopy(probe), path, float(lo), key)
            _set(copy.deepcopy(probe), path, float(hi), key)
            axes[path] = {"min": float(lo), "max": float(hi), "log": log}
            continue
        if not isinstance(values, list):
            raise _fail(key, "a list of values", values)
        if not values:
            raise _fail(key, "a non-empty list of values (an axis needs at least one)", values)
        checked = []
        for i, v in enumerate(values):
            p = copy.deepcopy(probe)
            _set(p, path, v, f"{key}[{i}]")
            checked.append(_get(p, path))
        axes[path] = checked
    return axes


def _get(params: dict, path: str):
    v = params
    for part in path.split("."):
        v = v[part]
    return v


def _combinations(axes: dict, sampling: str, samples: int, seed: int) -> list[dict]:
    names = list(axes)
    if not names:
        return [{}]
    if sampling == "grid":
        return [dict(zip(names, combo)) for combo in itertools.product(*(axes[n] for n in names))]
    if sampling == "zip":
        lengths = {n: len(axes[n]) for n in names}
        if len(set(lengths.values())) > 1:
            raise ScenarioError("axes: expected lists of equal length with sampling = \"zip\", got lengths "
                                + ", ".join(f"{n}={k}" for n, k in lengths.items()))
        return [dict(zip(names, combo)) for combo in zip(*(axes[n] for n in names))]
    rng = np.random.default_rng(seed)
    out = []
    for _ in range(samples):
        row = {}
        for n in names:
            ax = axes[n]
            if isinstance(ax, dict):
                u = float(rng.random())
                if ax["log"]:
                    row[n] = float(np.exp(np.log(ax["min"]) + u * (np.log(ax["max"]) - np.log(ax["min"]))))
                else:
                    row[n] = float(ax["min"] + u * (ax["max"] - ax["min"]))
            else:
                row[n] = copy.deepcopy(ax[int(rng.integers(len(ax)))])
        out.append(row)
    return out


# -- per-scenario checks ----------------------------------------------------------------------------
def design_path(design: str, root: os.PathLike | str | None):
    """The design a scenario names: a built-in name as it is, a script path resolved against ``root``."""
    from ..designs import BUILTIN

    key = design.strip().replace("-", "_").replace(" ", "_")
    if key in BUILTIN:
        return key
    p = Path(design)
    if not p.is_absolute() and root is not None:
        p = Path(root) / p
    return str(p)


def experiment_config(params: Mapping) -> ExperimentConfig:
    """The :class:`~workbench.experiment.ExperimentConfig` of a scenario."""
    e = dict(params["experiment"])
    e["band"] = tuple(e["band"])
    return ExperimentConfig(**e)


def build_stages(params: Mapping) -> tuple[Stage, Stage]:
    """The scenario's stage in the experiment and the true stage of the validation (they differ
    by what ``after_fit`` names: those act on the second only)."""
    model = Stage().model
    names = [model.mode_names[i] for i in model.indices("flexible")]
    unknown = sorted(set(params["modes"]) - set(names))
    if unknown:
        raise ConfigError(f"modes: unknown flexible mode {unknown[0]!r}; expected one of {', '.join(names)}")
    parts: dict[str, list] = {k: [] for k in AFTER_FIT}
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


def _check_scenario(params: dict, combo: dict, root, designs: dict) -> None:
    """Everything about one scenario that can be checked without running it; an error names the
    axes that made the scenario (or the base key when no axis touches it)."""
    def name(*heads):
        swept = [a for a in combo if a.split(".")[0] in heads]
        if not swept:
            return f"base.{heads[0]}"
        return ", ".join(f"axes.{a}" for a in swept) + " (scenario " + ", ".join(
            f"{k}={v!r}" for k, v in combo.items()) + ")"

    stage_keys = ("effects", "hidden_effect", "payload", "frequency_scale", "damping_scale", "modes", "delay_s",
                  "lowpass_hz", "after_fit")
    try:
        stage, _ = build_stages(params)
    except WorkbenchError as exc:
        raise ScenarioError(f"{name(*stage_keys)}: {exc}") from exc
    loops = [a for a in params["validation"]["crossover_axes"] if a not in stage.output_names]
    if loops:
        raise ScenarioError(f"{name('validation')}: crossover_axes: expected loops among "
                            f"{', '.join(stage.output_names)}, got {loops[0]!r}")
    try:
        experiment_config(params)
    except WorkbenchError as exc:
        raise ScenarioError(f"{name('experiment')}: {exc}") from exc
    where = name("design") + ": "
    d = params["design"]
    if d not in designs:
        from ..designs import load_design

        try:
            load_design(design_path(d, root))
            designs[d] = None
        except WorkbenchError as exc:
            designs[d] = exc
    if designs[d] is not None:
        raise ScenarioError(f"{where}expected a built-in design (baseline, pole_placement, mpc_modal) or a "
                            f"design script defining design(model, **targets), got {d!r} ({designs[d]})")


# -- the file -------------------------------------------------------------------------------------
def parse_spec(doc: Mapping, *, name: str = "sweep", path: str | os.PathLike | None = None) -> SweepSpec:
    """Check a parsed scenario file and expand it into scenarios.

    Parameters
    ----------
    doc : mapping
        The file's tables (``sweep``, ``base``, ``axes``).
    name : str
        Default name of the sweep.
    path : path, optional
        The file (design scripts are resolved against its folder).

    Returns
    -------
    SweepSpec

    Raises
    ------
    ScenarioError
        On an unknown key, a value of the wrong type, an empty axis, an unknown design or effect.
    """
    doc = _table(doc, "file")
    for k in doc:
        if k not in ("sweep", "base", "axes"):
            raise _unknown("file", k, ("sweep", "base", "axes"))
    sweep = _table(doc.get("sweep", {}), "sweep")
    for k in sweep:
        if k not in SWEEP_KEYS:
            raise _unknown("sweep", k, SWEEP_KEYS)
    sname = sweep.get("name", name)
    if not isinstance(sname, str) or not sname.strip():
        raise _fail("sweep.name", "a non-empty string", sname)
    description = sweep.get("description", "")
    if not isinstance(description, str):
        raise _fail("sweep.description", "a string", description)
    sampling = sweep.get("sampling", "grid")
    if sampling not in SAMPLINGS:
        raise _fail("sweep.sampling", "one of " + ", ".join(SAMPLINGS), sampling)
    samples = sweep.get("samples", SWEEP_KEYS["samples"][1])
    if isinstance(samples, bool) or not isinstance(samples, int) or samples < 1:
        raise _fail("sweep.samples", "an integer >= 1", samples)
    seed = sweep.get("seed", 0)
    if isinstance(seed, bool) or not isinstance(seed, int) or seed < 0:
        raise _fail("sweep.seed", "an integer >= 0", seed)
    base = _base(doc.get("base", {}))
    axes = _axes(doc.get("axes", {}), sampling)
    if "samples" in sweep and sampling != "random":
        raise _fail("sweep.samples", "no samples unless sampling = \"random\"", samples)
    map_axes = sweep.get("map")
    if map_axes is not None:
        if not (isinstance(map_axes, list) and len(map_axes) == 2 and all(isinstance(a, str) for a in map_axes)):
            raise _fail("sweep.map", "a list of two axis names", map_axes)
        bad = [a for a in map_axes if a not in axes]
        if bad:
            raise ScenarioError(f"sweep.map: unknown axis {bad[0]!r}; expected two of {', '.join(axes) or '(none)'}")
    root = Path(path).parent if path is not None else Path.cwd()
    scenarios, seen, designs = [], set(), {}
    if not any(a.split(".")[0] == "design" for a in axes):
        _check_scenario(base, {}, root, designs)
    for combo in _combinations(axes, sampling, samples, seed):
        params = copy.deepcopy(base)
        for axis, value in combo.items():
            _set(params, axis, value, f"axes.{axis}")
        _normalize(params)
        _check_scenario(params, combo, root, designs)
        sid = scenario_id(params)
        if sid in seen:   # the same scenario twice (e.g. a random draw repeated): run it once
            continue
        seen.add(sid)
        scenarios.append(Scenario(sid, params, dict(combo)))
    return SweepSpec(name=sname.strip(), description=description, sampling=sampling,
                     path=Path(path) if path is not None else None, base=base, axes=axes,
                     scenarios=tuple(scenarios), map_axes=tuple(map_axes or ()), seed=seed)


def load_spec(path: str | os.PathLike) -> SweepSpec:
    """Read, check and expand a scenario file (TOML); see :func:`parse_spec`."""
    p = Path(path)
    if not p.is_file():
        raise ScenarioError(f"FILE: expected a scenario file (.toml), no such file {str(p)!r}")
    try:
        doc = tomllib.loads(p.read_text(encoding="utf-8"))
    except tomllib.TOMLDecodeError as exc:
        raise ScenarioError(f"FILE: expected valid TOML in {str(p)!r}, got {exc}") from exc
    return parse_spec(doc, name=p.stem, path=p)
