"""Scenario files: reading, checking against the schema, the expansion into scenarios and their ids.

A scenario file (TOML, ``docs/scenarios.md``) has three tables: ``[sweep]`` (how the axes are
combined), ``[base]`` (the parameters every scenario starts from) and ``[axes]`` (the
parameters to sweep, each a list of values). Their keys are the models of
:mod:`~workbench.sweep.schema` (``docs/scenario-schema.md``). :func:`load_spec` reads and
checks the whole file before anything runs; every error is a :class:`ScenarioError` naming the
key.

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
workbench.sweep.schema.ScenarioError: base.payload: expected a number > 0, got 'heavy'
"""

from __future__ import annotations

import copy
import hashlib
import itertools
import json
import os
import tomllib
import typing
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from pydantic import BaseModel, ValidationError

from .schema import AFTER_FIT, SAMPLINGS, BaseTable, ScenarioError, ScenarioFile, first_error, scenario_error, validate
from .stages import build_stages, check_scenario, design_path, experiment_config, where

__all__ = ["ScenarioError", "Scenario", "SweepSpec", "load_spec", "parse_spec", "scenario_id", "canonical_json",
           "build_stages", "experiment_config", "design_path", "SAMPLINGS", "AFTER_FIT"]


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
def canonical_json(value: Any) -> str:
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


# -- dotted keys ------------------------------------------------------------------------------------
def _flatten(table: Mapping, prefix: str = "", *, stop: Callable[[Any], bool] | None = None) -> list[tuple[str, Any]]:
    """``{"a": {"b": 1}}`` -> ``[("a.b", 1)]`` (an empty table kept as one); ``stop(value)`` keeps a table whole."""
    out: list[tuple[str, Any]] = []
    for k, v in table.items():
        path = f"{prefix}.{k}" if prefix else str(k)
        if isinstance(v, Mapping) and v and not (stop and stop(v)):
            out += _flatten(v, path, stop=stop)
        else:
            out.append((path, v))
    return out


def _put(tree: dict, path: str, value: Any) -> dict:
    """Set ``value`` at the dotted ``path`` of ``tree`` (tables made on the way); returns ``tree``."""
    *heads, last = path.split(".")
    node = tree
    for part in heads:
        if not isinstance(node.get(part), dict):
            node[part] = {}
        node = node[part]
    if isinstance(value, Mapping) and isinstance(node.get(last), dict):
        for k, v in value.items():
            _put(node[last], k, v)
    else:
        node[last] = copy.deepcopy(value)
    return tree


def _nest(table: Mapping) -> dict:
    """A table whose keys may be dotted (``"modes.m1.frequency_scale" = 0.9``) as nested tables."""
    tree: dict = {}
    for path, value in _flatten(table):
        _put(tree, path, value)
    return tree


def _get(params: Mapping, path: str) -> Any:
    v: Any = params
    for part in path.split("."):
        v = v[part]
    return v


def _normalize(params: dict) -> dict:
    """``params`` with the per-mode factors that change nothing (both 1) left out, so that a
    scenario has one resolved form (and one id)."""
    params["modes"] = {m: v for m, v in sorted(params["modes"].items())
                       if v.get("frequency_scale", 1.0) != 1.0 or v.get("damping_scale", 1.0) != 1.0}
    return params


def _resolved(model: BaseModel) -> dict:
    return _normalize(model.model_dump(mode="json"))


def _is_table(path: str) -> bool:
    """Whether the parameter at the dotted ``path`` of ``[base]`` is a table (a design target is not)."""
    annotation: Any = BaseTable
    for part in path.split("."):
        if isinstance(annotation, type) and issubclass(annotation, BaseModel):
            annotation = annotation.model_fields[part].annotation
        elif typing.get_origin(annotation) is dict:
            annotation = typing.get_args(annotation)[1]
    return typing.get_origin(annotation) is dict or (isinstance(annotation, type)
                                                     and issubclass(annotation, BaseModel))


# -- axes -------------------------------------------------------------------------------------------
def _is_range(value: Any) -> bool:
    return isinstance(value, Mapping) and set(value) <= {"min", "max", "log"} and {"min", "max"} <= set(value)


def _axis_value(base: dict, path: str, value: Any, key: str) -> Any:
    """``value`` of the axis ``path`` checked on the base and resolved (an integer of a float key a float)."""
    model = validate(BaseTable, _put(copy.deepcopy(base), path, value), "axes", key=key,
                     depth=len(path.split(".")))
    return _get(model.model_dump(mode="json"), path)


def _axes(table: Mapping, sampling: str, base: dict) -> dict:
    for k in table:
        if str(k).split(".")[0] not in BaseTable.model_fields:
            raise ScenarioError(f"axes: unknown key {k!r}; expected one of {', '.join(BaseTable.model_fields)}")
    axes: dict[str, Any] = {}
    for path, values in _flatten(table, stop=_is_range):
        key = f"axes.{path}"
        if _is_range(values):
            if sampling != "random":
                raise ScenarioError(f"{key}: expected a list of values (a {{min, max}} range needs sampling = "
                                    f"\"random\"), got {values!r}")
            lo, hi = (_axis_value(base, path, values[k], key) for k in ("min", "max"))
            log = values.get("log", False)
            if not (isinstance(lo, float) and isinstance(hi, float) and lo < hi) or not isinstance(log, bool) \
                    or (log and lo <= 0):
                raise ScenarioError(f"{key}: expected {{min, max[, log]}} of numbers with min < max (min > 0 with "
                                    f"log = true), got {values!r}")
            axes[path] = {"min": lo, "max": hi, "log": log}
        elif not isinstance(values, list):
            raise ScenarioError(f"{key}: expected a list of values, got {values!r}")
        elif not values:
            raise ScenarioError(f"{key}: expected a non-empty list of values (an axis needs at least one), got []")
        else:
            axes[path] = [_axis_value(base, path, v, f"{key}[{i}]") for i, v in enumerate(values)]
        if _is_table(path):
            raise ScenarioError(f"{key}: expected a list of values of one parameter (each key of the table is an "
                                f"axis of its own: {path}.KEY), got {values!r}")
    return axes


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


def _scenario_params(base: dict, combo: Mapping[str, Any]) -> dict:
    """The resolved parameters of the base with the values of ``combo``, checked together."""
    tree = copy.deepcopy(base)
    for axis, value in combo.items():
        _put(tree, axis, value)
    try:
        return _resolved(BaseTable.model_validate(tree))
    except ValidationError as exc:   # values fine on their own, not together (e.g. a band above fs/2)
        head = str(first_error(exc)["loc"][0])
        raise ScenarioError(f"{where(combo, head)}: {scenario_error(BaseTable, exc, '')}") from None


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
    file = validate(ScenarioFile, doc, "")
    sweep = file.sweep
    base = _resolved(validate(BaseTable, _nest(file.base), "base"))
    axes = _axes(file.axes, sweep.sampling, base)
    if "samples" in sweep.model_fields_set and sweep.sampling != "random":
        raise ScenarioError(f"sweep.samples: expected no samples unless sampling = \"random\", got {sweep.samples}")
    if sweep.map is not None:
        bad = [a for a in sweep.map if a not in axes]
        if bad:
            raise ScenarioError(f"sweep.map: unknown axis {bad[0]!r}; expected two of {', '.join(axes) or '(none)'}")
    root = Path(path).parent if path is not None else Path.cwd()
    scenarios, seen = [], set()
    designs: dict = {}
    if not any(a.split(".")[0] == "design" for a in axes):
        check_scenario(base, {}, root, designs)
    for combo in _combinations(axes, sweep.sampling, sweep.samples, sweep.seed):
        params = _scenario_params(base, combo)
        check_scenario(params, combo, root, designs)
        sid = scenario_id(params)
        if sid in seen:   # the same scenario twice (e.g. a random draw repeated): run it once
            continue
        seen.add(sid)
        scenarios.append(Scenario(sid, params, dict(combo)))
    return SweepSpec(name=sweep.name or name, description=sweep.description, sampling=sweep.sampling,
                     path=Path(path) if path is not None else None, base=base, axes=axes,
                     scenarios=tuple(scenarios), map_axes=tuple(sweep.map or ()), seed=sweep.seed)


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
