"""The scenario file's schema: pydantic models of its tables, their error messages and their docs.

One model per table of a scenario file (``docs/scenario-schema.md``): :class:`SweepTable`
(``[sweep]``), :class:`BaseTable` (``[base]``, whose keys are also the axes) with its
:class:`ModeFactors`, ``ExperimentTable`` (``[base.experiment]``, built from the fields, types,
defaults and docstring of :class:`~workbench.experiment.ExperimentConfig`, whose own checks
it runs), :class:`FitTable` and :class:`ValidationTable`. The models are strict (an integer is
a number, a number is not a string, ``true`` is not a number) and refuse unknown keys.

:func:`validate` turns pydantic's errors into one :class:`ScenarioError` naming the key, what
was expected (worded from the field's type and bounds, the same words as the docs) and what was
found; :func:`schema_markdown` writes the tables of the docs page from the same models.

Examples
--------
>>> base = validate(BaseTable, {"payload": 0.8, "experiment": {"noise": 0.02}}, "base")
>>> base.payload, base.experiment.noise, base.experiment.fs
(0.8, 0.02, 10000.0)
>>> validate(BaseTable, {"experiment": {"periods": 3}}, "base")
Traceback (most recent call last):
...
workbench.sweep.schema.ScenarioError: base.experiment: unknown key 'periods'; expected one of fs, period, ...
"""

from __future__ import annotations

import dataclasses
import inspect
import json
import re
import types
import typing
from collections.abc import Mapping
from typing import Annotated, Any, Literal, TypeVar, Union

import annotated_types as at
from pydantic import (
    AfterValidator,
    BaseModel,
    ConfigDict,
    Field,
    PlainValidator,
    ValidationError,
    create_model,
    model_validator,
)
from pydantic.fields import FieldInfo
from pydantic.json_schema import JsonDict
from pydantic_core import PydanticCustomError

from .._checks import is_number
from ..effects import parse_effect
from ..errors import ConfigError, WorkbenchError
from ..experiment import ExperimentConfig

__all__ = ["ScenarioError", "SweepTable", "BaseTable", "ModeFactors", "ExperimentTable", "FitTable",
           "ValidationTable", "ScenarioFile", "AFTER_FIT", "SAMPLINGS", "validate", "valid_keys", "expected",
           "first_error", "scenario_error", "config_of_table", "schema_markdown"]


class ScenarioError(ConfigError):
    """A scenario file is not valid: the message names the key, what was expected and what was found."""


AFTER_FIT = ("effects", "hidden_effect", "payload", "drift", "delay_s", "lowpass_hz")
SAMPLINGS = ("grid", "zip", "random")
Sampling = Literal["grid", "zip", "random"]
AfterFit = Literal["effects", "hidden_effect", "payload", "drift", "delay_s", "lowpass_hz"]


@dataclasses.dataclass(frozen=True)
class _Expect:
    """Annotation metadata: what a value must be, in words, where the type alone does not say it."""

    text: str
    doc_type: str


def _fail(message: str) -> PydanticCustomError:
    """An error whose message is the whole text (a check of our own, not a type)."""
    return PydanticCustomError("workbench", "{message}", {"message": message})


class _Table(BaseModel):
    """A table of a scenario file: strict types, unknown keys refused, immutable."""

    model_config = ConfigDict(extra="forbid", strict=True, frozen=True, allow_inf_nan=False,
                              validate_default=False)


def _field(default: Any, meaning: str, *, shown: str | None = None, **bounds: Any) -> Any:
    """A field with its meaning (the docs' text) and, optionally, the default as the docs show it;
    a table's default is its model (every key at its default)."""
    extra: JsonDict | None = {"shown": shown} if shown is not None else None
    if isinstance(default, type):
        return Field(default_factory=default, description=meaning, json_schema_extra=extra, **bounds)
    if isinstance(default, (list, dict)):
        value = default
        return Field(default_factory=lambda: type(value)(value), description=meaning, json_schema_extra=extra,
                     **bounds)
    return Field(default, description=meaning, json_schema_extra=extra, **bounds)


# -- the tables ------------------------------------------------------------------------------------
class SweepTable(_Table):
    """``[sweep]``: how the axes combine."""

    name: Annotated[str, _Expect("a non-empty string", "str"), at.MinLen(1)] | None = _field(
        None, "name of the sweep (report title)", shown="the file's stem")
    description: str = _field("", "what the sweep asks (report text)")
    sampling: Sampling = _field(
        "grid", "how the axes combine: `grid` (every combination), `zip` (the i-th values of every axis together; "
        "equal lengths) or `random` (`samples` draws, seeded; an axis may then be a range "
        "`{ min = 0.5, max = 1.0 }`, uniform, or log-uniform with `log = true`; draws that repeat a "
        "scenario run once)")
    samples: int = _field(16, "scenarios drawn with `sampling = \"random\"` (only then)", ge=1)
    seed: int = _field(0, "seed of the random sampling (the experiments' seed is `base.seed`)", ge=0)
    map: Annotated[list[str], _Expect("a list of two axis names", "list of 2 str"), at.Len(2, 2)] | None = _field(
        None, "the two axes of the maps (pass/fail, mean crossover, mean ‖S‖∞)", shown="the first two numeric axes")

    @model_validator(mode="before")
    @classmethod
    def _strip_name(cls, data: Any) -> Any:
        if isinstance(data, Mapping) and isinstance(data.get("name"), str):
            return {**data, "name": data["name"].strip()}
        return data


class ModeFactors(_Table):
    """``[base.modes.<name>]``: one flexible mode's factors, on top of the global ones."""

    frequency_scale: float = _field(1.0, "factor on this mode's frequency", gt=0)
    damping_scale: float = _field(1.0, "factor on this mode's damping ratio", gt=0)


def _numpydoc_parameters(doc: str | None) -> dict[str, str]:
    """The ``Parameters`` section of a numpydoc docstring: name -> its text on one line."""
    lines = inspect.cleandoc(doc or "").splitlines()
    out: dict[str, str] = {}
    try:
        start = next(i for i, line in enumerate(lines[:-1]) if line.strip() == "Parameters"
                     and set(lines[i + 1].strip()) == {"-"}) + 2
    except StopIteration:
        return out
    name = None
    for line in lines[start:]:
        if line.strip() and set(line.strip()) == {"-"}:   # the next section's underline: its title was no name
            out.pop(name or "", None)
            break
        if line and not line[0].isspace():
            name = line.split(":")[0].strip()
            out[name] = ""
        elif name is not None and line.strip():
            out[name] = (out[name] + " " + line.strip()).strip()
    return {k: re.sub(r":\w+:`~?([\w.]+)`", r"`\1`", v).replace("``", "`") for k, v in out.items()}


def _config_field(annotation: Any) -> Any:
    """A dataclass field's type as a TOML value: a tuple becomes a list of that length."""
    if typing.get_origin(annotation) is tuple:
        args = typing.get_args(annotation)
        if args and args[-1] is not Ellipsis and len(set(args)) == 1:
            return Annotated[list[args[0]], at.Len(len(args), len(args))]  # type: ignore[valid-type]
    return annotation


def _experiment_table() -> type[_Table]:
    """``[base.experiment]``: the fields of :class:`~workbench.experiment.ExperimentConfig`."""
    hints = typing.get_type_hints(ExperimentConfig)
    meaning = _numpydoc_parameters(ExperimentConfig.__doc__)
    fields: dict[str, Any] = {}
    for f in dataclasses.fields(ExperimentConfig):
        default = list(f.default) if isinstance(f.default, tuple) else f.default
        fields[f.name] = (_config_field(hints[f.name]), _field(default, meaning.get(f.name, "")))

    def check(self: _Table) -> _Table:
        try:
            config_of_table(self.model_dump())
        except WorkbenchError as exc:
            raise _fail(str(exc)) from exc
        return self

    validators: dict[str, Any] = {"_check": model_validator(mode="after")(check)}
    return create_model("ExperimentTable", __base__=_Table, __doc__=_experiment_table.__doc__,
                        __validators__=validators, **fields)


def config_of_table(table: Mapping[str, Any]) -> ExperimentConfig:
    """The :class:`~workbench.experiment.ExperimentConfig` of an experiment table (lists as tuples)."""
    values: dict[str, Any] = {k: tuple(v) if isinstance(v, list) else v for k, v in table.items()}
    return ExperimentConfig(**values)


ExperimentTable = _experiment_table()


class FitTable(_Table):
    """``[base.fit]``: identify -> modal -> fit (`workbench.fit.fit_dataset`)."""

    fit_delay: bool = _field(True, "fit one input delay common to all inputs (needed when the stage has one)")
    refine: Literal["auto", "sml", "frf"] = _field("auto", "the refinement: `auto`, `sml` or `frf`")
    order: int = _field(0, "subspace order (`0`: the automatic choice)", ge=0)


class ValidationTable(_Table):
    """``[base.validation]``: what the loop on the true stage must meet, on top of the design's own targets."""

    crossover_hz: float | None = _field(None, "lowest crossover (Hz) the loops of `crossover_axes` must keep, within "
                                        "`crossover_tolerance`", shown="the design's", gt=0)
    crossover_tolerance: float | None = _field(None, "relative tolerance of `crossover_hz`",
                                               shown="the design's (0.05)", ge=0)
    crossover_axes: list[str] = _field([], "the loops the crossover target covers, e.g. `[\"x\", \"y\", \"z\"]` "
                                       "(`[]`: all loops)")
    s_max_db: float | None = _field(None, "stable and ‖S‖∞ at most this (dB)", shown="the design's")
    flexible_damping: float | None = _field(None, "least closed-loop damping in the flexible bands (`0`: not "
                                            "checked)", shown="the design's", ge=0)
    robust_shift: float | None = _field(None, "flexible frequencies x (1 -/+ `robust_shift`) must stay stable within "
                                        "`robust_s_max_db` (`0`: not checked; costs two more loop evaluations)",
                                        shown="the design's (0.03)", ge=0)
    robust_s_max_db: float | None = _field(None, "‖S‖∞ limit of the shifted loops", shown="the design's")
    band_margin: float = _field(0.2, "relative half-width of the damping band around each flexible mode", gt=0)


def _effect_text(text: str) -> str:
    if text:
        try:
            parse_effect(text)
        except WorkbenchError as exc:
            raise _fail(str(exc)) from exc
    return text


def _target_value(value: Any) -> Any:
    """A design target as given (an integer stays one: a design may need it)."""
    if isinstance(value, (bool, str)) or is_number(value):
        return value
    if isinstance(value, list) and all(is_number(v) for v in value):
        return list(value)
    if isinstance(value, list) and all(isinstance(v, Mapping) and all(
            isinstance(x, str) or is_number(x) for x in v.values()) for v in value):
        return [dict(v) for v in value]
    raise PydanticCustomError("target", "not a design target")


_TARGET = "a number, a string, true/false, a list of numbers or a list of tables"
Target = Annotated[Any, PlainValidator(_target_value), _Expect(_TARGET, "number, str, bool or list")]
EffectText = Annotated[str, AfterValidator(_effect_text)]


class BaseTable(_Table):
    """``[base]``: the parameters every scenario starts from; each is also an axis (dotted)."""

    seed: int = _field(0, "seed of the experiment (noise, disturbance, multisine phases)", ge=0)
    effects: list[EffectText] = _field(
        [], "stage effects in effect text (as `workbench experiment --effect`; `workbench experiment --help` lists "
        "them), e.g. `\"disturbance:std=1e-4,cutoff_hz=20\"`; on the stage in the experiment and the validation")
    hidden_effect: EffectText = _field(
        "", "one more stage effect in effect text, e.g. a model-reality gap of the gap library (`docs/gap.md`): "
        "`\"parasitic:axis=y,frequency_hz=3,damping=0.05\"`, `\"friction:axis=y,force=200,velocity_scale=1e-4\"`; "
        "`\"\"` for none. Sweep it to compare gaps")
    payload: float = _field(1.0, "scale of the rigid-mode `b` rows (`workbench.effects.Payload`, effect text "
                            "`payload:scale=S`): `0.8` is a 25 % heavier moving body", gt=0)
    frequency_scale: float = _field(1.0, "factor on every flexible mode's frequency (`ModeShift`)", gt=0)
    damping_scale: float = _field(1.0, "factor on every flexible mode's damping ratio", gt=0)
    modes: dict[str, ModeFactors] = _field(
        {}, "per flexible mode (by name: `m1` 918 Hz, `m2` 1031 Hz): `frequency_scale`, `damping_scale` on top of "
        "the global factors (`[base.modes.<name>]`)")
    after_fit: list[AfterFit] = _field(
        [], "what changes after the identification: these act on the validation stage only, the fitted model never "
        "sees them. Any of " + ", ".join(f"`{a}`" for a in AFTER_FIT) + " (`drift`: the frequency and damping "
        "factors)")
    delay_s: float = _field(0.0, "input delay of the stage in seconds (`InputDelay`, on top of `effects`)", ge=0)
    lowpass_hz: float = _field(0.0, "first-order actuator low-pass cut-off in Hz (`0`: none)", ge=0)
    design: str = _field("pole_placement", "`baseline`, `pole_placement`, `mpc_modal` or a design script (`.py`, "
                         "relative to the scenario file; it must define `design(model, **targets)`)")
    targets: dict[str, Target] = _field(
        {}, "design targets, passed as `design(model, **targets)`; `fs` is the experiment's rate unless given. "
        "`workbench design DESIGN --list-targets` lists a design's. The robust option of the searched pole "
        "placement: `robust_shift = 0.06`, `delay_samples = [1.0, 2.5]`, `variants = [{name = \"heavy\", "
        "payload = 0.8}]` make it hold on those variants of its model too")
    experiment: ExperimentTable = _field(  # type: ignore[valid-type]
        ExperimentTable, "the closed-loop experiment (`[base.experiment]`)", shown="see below")
    fit: FitTable = _field(FitTable, "identify -> modal -> fit (`[base.fit]`)", shown="see below")
    validation: ValidationTable = _field(ValidationTable, "what the loop on the true stage must meet "
                                         "(`[base.validation]`)", shown="see below")


class ScenarioFile(_Table):
    """A scenario file's top level; ``base`` and ``axes`` are checked on their own (their keys may be dotted)."""

    sweep: SweepTable = Field(default_factory=SweepTable)
    base: dict[str, Any] = Field(default_factory=dict)
    axes: dict[str, Any] = Field(default_factory=dict)


# -- errors -----------------------------------------------------------------------------------------
M = TypeVar("M", bound=BaseModel)


def _strip_optional(annotation: Any) -> Any:
    if typing.get_origin(annotation) in (Union, types.UnionType):
        args = [a for a in typing.get_args(annotation) if a is not type(None)]
        if len(args) == 1:
            return args[0]
    return annotation


def _unpack(annotation: Any, metadata: list[Any] | tuple[Any, ...] = ()) -> tuple[Any, list[Any]]:
    """``annotation`` without ``Optional`` and ``Annotated``, and the metadata gathered on the way."""
    meta = list(metadata)
    annotation = _strip_optional(annotation)
    while typing.get_origin(annotation) is Annotated:
        args = typing.get_args(annotation)
        annotation, meta = _strip_optional(args[0]), meta + list(args[1:])
    return annotation, meta


def _describe(annotation: Any, metadata: list[Any] | tuple[Any, ...] = ()) -> tuple[str, str]:
    """What a value of this type must be (the error's words) and its type as the docs show it."""
    annotation, meta = _unpack(annotation, metadata)
    for m in meta:
        if isinstance(m, _Expect):
            return m.text, m.doc_type
    bound = ""
    for m in meta:
        if isinstance(m, at.Gt):
            bound = f" > {m.gt:g}"
        elif isinstance(m, at.Ge):
            bound = f" >= {m.ge:g}"
    length = next((m.min_length for m in meta if isinstance(m, at.Len) and m.min_length == m.max_length), None)
    origin = typing.get_origin(annotation)
    if annotation is bool:
        return "true or false", "bool"
    if annotation is int:
        return "an integer" + bound, "int" + bound
    if annotation is float:
        return "a number" + bound, "float" + bound
    if annotation is str:
        return "a string", "str"
    if origin is Literal:
        values = [str(v) for v in typing.get_args(annotation)]
        return "one of " + ", ".join(values), "one of " + ", ".join(f"`{v}`" for v in values)
    if origin is list:
        item, item_meta = _unpack(typing.get_args(annotation)[0])
        n = f"{length} " if length else ""
        if typing.get_origin(item) is Literal:
            return "a list of " + ", ".join(str(v) for v in typing.get_args(item)), "list of str"
        words, doc = _describe(item, item_meta)
        plural = {"a number": "numbers", "a string": "strings", "an integer": "integers"}.get(words, "values")
        return f"a list of {n}{plural}", f"list of {n}{doc}"
    if origin is dict or (isinstance(annotation, type) and issubclass(annotation, BaseModel)):
        return "a table", "table"
    return "a value", "value"   # pragma: no cover


def _walk(model: type[BaseModel], loc: tuple[int | str, ...]) -> tuple[Any, list[Any]]:
    """The type (and its metadata) at ``loc`` inside ``model``; list indices stay at the list."""
    annotation: Any = model
    meta: list[Any] = []
    for part in loc:
        bare, _ = _unpack(annotation)
        if isinstance(part, int) and typing.get_origin(bare) is list:
            continue
        if isinstance(bare, type) and issubclass(bare, BaseModel) and part in bare.model_fields:
            info: FieldInfo = bare.model_fields[str(part)]
            annotation, meta = info.annotation, list(info.metadata)
        elif typing.get_origin(bare) is dict:
            annotation, meta = typing.get_args(bare)[1], []
        else:
            break
    return annotation, meta


def valid_keys(model: type[BaseModel], loc: tuple[int | str, ...] = ()) -> tuple[str, ...]:
    """The keys of the table at ``loc`` inside ``model`` (empty when it is not a table of fixed keys)."""
    bare, _ = _unpack(_walk(model, loc)[0])
    return tuple(bare.model_fields) if isinstance(bare, type) and issubclass(bare, BaseModel) else ()


def expected(model: type[BaseModel], loc: tuple[int | str, ...]) -> str:
    """What the value at ``loc`` inside ``model`` must be, in the words of the error messages."""
    return _describe(*_walk(model, loc))[0]


def _key(prefix: str, loc: tuple[int | str, ...]) -> str:
    out = prefix
    for part in loc:
        out += f"[{part}]" if isinstance(part, int) else (f".{part}" if out else str(part))
    return out or "file"


def first_error(exc: ValidationError) -> Any:
    """The error a message reports: the first unknown key, else the first error."""
    return sorted(exc.errors(), key=lambda e: e["type"] != "extra_forbidden")[0]


def scenario_error(model: type[BaseModel], exc: ValidationError, prefix: str, *,
                   key: str | None = None, depth: int = 0) -> ScenarioError:
    """One :class:`ScenarioError` for ``exc`` (its first error; an unknown key first).

    ``prefix`` is the dotted key of the table ``model`` validated (``"base"``); ``key``, when
    given, names every value error instead (an axis value: ``"axes.payload[1]"``, of a parameter
    ``depth`` keys deep: a check of an item inside the value adds the item's index).
    """
    err = first_error(exc)
    loc = tuple(err["loc"])
    if err["type"] == "extra_forbidden":
        parent = loc[:-1]
        return ScenarioError(f"{_key(prefix, parent)}: unknown key {loc[-1]!r}; expected one of "
                             f"{', '.join(valid_keys(model, parent))}")
    if err["type"] == "workbench":
        where = _key(key, loc[depth:]) if key is not None else _key(prefix, loc)
        return ScenarioError(f"{where}: {err['ctx']['message']}")
    fields = tuple(p for p in loc if not isinstance(p, int))
    value = err["input"]
    if len(fields) < len(loc):   # an item of a list: the whole list's words, the item as found
        loc = loc[:max(i for i, p in enumerate(loc) if not isinstance(p, int)) + 1]
    where = key if key is not None else _key(prefix, loc)
    return ScenarioError(f"{where}: expected {expected(model, loc)}, got {value!r}")


def validate(model: type[M], data: Any, prefix: str, *, key: str | None = None, depth: int = 0) -> M:
    """``data`` as a ``model``, or a :class:`ScenarioError` naming the key (see :func:`scenario_error`)."""
    if not isinstance(data, Mapping):
        raise ScenarioError(f"{prefix or 'file'}: expected a table, got {data!r}")
    try:
        return model.model_validate(dict(data))
    except ValidationError as exc:
        raise scenario_error(model, exc, prefix, key=key, depth=depth) from None


# -- docs -------------------------------------------------------------------------------------------
def _shown(value: Any) -> str:
    return "`" + json.dumps(value, ensure_ascii=False) + "`"


def _rows(model: type[BaseModel], prefix: str = "") -> list[str]:
    rows = []
    for name, info in model.model_fields.items():
        _, doc_type = _describe(info.annotation, info.metadata)
        extra = info.json_schema_extra if isinstance(info.json_schema_extra, dict) else {}
        if "shown" in extra:
            default = str(extra["shown"])
        else:
            default = _shown(info.get_default(call_default_factory=True))
        rows.append(f"| `{prefix}{name}` | {doc_type} | {default} | {info.description or ''} |")
    return rows


#: The tables of the docs page: (heading, model, the lines before the table).
_SECTIONS: tuple[tuple[str, type[BaseModel], str], ...] = (
    ("`[sweep]`", SweepTable, "How the axes combine."),
    ("`[base]` (and the axes)", BaseTable,
     "The parameters every scenario starts from. Each is also an axis: `[axes]` lists values of any of "
     "them, dotted (`payload`, `modes.m1.frequency_scale`, `targets.crossover_hz`, `experiment.noise`)."),
    ("`[base.modes.<name>]`", ModeFactors, "One flexible mode's factors, on top of the global ones."),
    ("`[base.experiment]`", ExperimentTable,
     "The closed-loop experiment: the fields of `workbench.experiment.ExperimentConfig`, whose own "
     "checks (bounds, the band inside (0, fs/2)) run on every value. The defaults are the demo's "
     "experiment (several seconds of fitting per scenario); the shipped sweeps use 0.2 s periods "
     "(`period = 2000`, `n_periods = 4`, `n_transient = 1`)."),
    ("`[base.fit]`", FitTable, "Identify -> modal -> fit (`workbench.fit.fit_dataset`)."),
    ("`[base.validation]`", ValidationTable,
     "The targets checked on the true stage are the design's own (the specification it returns, as "
     "`workbench design` stores it), with these keys on top."),
)


def schema_markdown() -> str:
    """The docs page of the scenario file's schema (``docs/scenario-schema.md``), from the models.

    Examples
    --------
    >>> text = schema_markdown()
    >>> "| `payload` | float > 0 | `1.0` |" in text and "| `period` | int | `10000` |" in text
    True
    """
    out = ["# Scenario file schema", "",
           "<!-- Generated from workbench/sweep/schema.py by `workbench sweep --schema`; do not edit. -->", "",
           "A scenario file (`docs/scenarios.md`) is TOML with three tables: `[sweep]`, `[base]` and `[axes]`. "
           "Every key below is checked before anything runs: an unknown key is an error that names the "
           "valid ones, a value of the wrong type an error that names the key, what was expected and what "
           "was found (an integer is a number; a number is not a string; `true` is not a number).", ""]
    for heading, model, text in _SECTIONS:
        out += [f"## {heading}", "", text, "", "| key | type | default | meaning |", "|---|---|---|---|",
                *_rows(model), ""]
    return "\n".join(out)
