"""Design scripts: loading them by path, their models and their command line.

A design script is a plain Python file that defines ``design(model, **targets) ->
LinearController`` and, when run, ``python designs/x.py --model MODEL.npz --out C.npz``
(:func:`script_main`). ``workbench design SCRIPT`` loads it by path with :mod:`importlib` (no
``sys.path`` changes). The designs shipped with the package are modules of the same form in
:mod:`workbench.designs`.
"""

from __future__ import annotations

import argparse
import importlib.util
import json
import os
import sys
import types
from collections.abc import Callable
from pathlib import Path

import numpy as np

from ..errors import ConfigError, ControllerError, ModelError, WorkbenchError
from ..io import jsonable
from ..models import ModalModel, paper_model
from .base import LinearController
from .baseline import rigid_gain
from .files import save_controller

__all__ = ["load_design_model", "load_design_model_file", "model_rate", "load_design_script", "parse_targets",
           "write_design", "script_main"]


def load_design_model(spec: str | os.PathLike) -> ModalModel:
    """The design model: ``"paper"`` for the paper's stage, else a fitted model file.

    Fitted model files are ``workbench.model/1`` with the modal extras written by
    ``workbench fit`` (:func:`workbench.fit.files.load_fitted_model`).
    """
    if str(spec) == "paper":
        return paper_model()
    path = Path(spec)
    if not path.is_file():
        raise ModelError(f"--model: expected a fitted model file or 'paper', no such file {str(path)!r}")
    from ..fit.files import load_fitted_model

    return load_fitted_model(path)


def model_rate(metadata: dict | None) -> float | None:
    """The sample rate (Hz) a model file records (``fs`` or ``fs_hz`` in its metadata), if any."""
    for key in ("fs", "fs_hz", "sample_rate_hz"):
        value = (metadata or {}).get(key)
        if isinstance(value, (int, float)) and not isinstance(value, bool) and value > 0:
            return float(value)
    return None


def load_design_model_file(spec: str | os.PathLike) -> tuple[ModalModel, dict]:
    """The design model and its file's metadata (``{}`` for ``"paper"``); see :func:`load_design_model`."""
    if str(spec) == "paper":
        return paper_model(), {}
    model = load_design_model(spec)
    from ..modelfile import load_model_file

    return model, load_model_file(spec)[2] or {}


def load_design_script(path: str | os.PathLike):
    """Import a design script by its path; it must define ``design(model, **targets)``."""
    path = Path(path)
    if not path.is_file():
        raise ConfigError(f"script: expected a design script (.py), no such file {str(path)!r}")
    name = f"workbench_design_{path.stem}"
    spec = importlib.util.spec_from_file_location(name, path)
    if spec is None or spec.loader is None:
        raise ConfigError(f"script: cannot import {str(path)!r} as a Python module")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    if not callable(getattr(module, "design", None)):
        raise ConfigError(f"script: {str(path)!r} must define design(model, **targets) -> LinearController")
    return module


def parse_targets(items) -> dict:
    """``["bandwidth_hz=200", "flexible_damping=0.2"]`` -> ``{"bandwidth_hz": 200.0, ...}``."""
    out: dict = {}
    for item in items or ():
        key, eq, val = str(item).partition("=")
        if not eq or not key.strip():
            raise ConfigError(f"--target: expected KEY=VALUE, got {item!r}")
        try:
            out[key.strip()] = json.loads(val)
        except json.JSONDecodeError:
            out[key.strip()] = val
    return out


def write_design(path, controller: LinearController, model: ModalModel, *, script: str = "", model_spec: str = "",
                 targets: dict | None = None, specification=None, predicted: dict | None = None,
                 verdicts=None):
    """Save a designed controller with what validation needs: the design model's rigid gain
    (the scan's feedforward), the rate ``fs`` and the :class:`~workbench.specification.Specification`
    (or its dict; checked by ``workbench validate``), and optionally the design model's own
    metrics ``predicted`` and the design's check of its own model ``verdicts`` (stored as
    ``design_verdicts``)."""
    if not isinstance(controller, LinearController):
        raise ControllerError(f"design: expected a LinearController from the script, got {type(controller).__name__}")
    meta = dict(script=_relative(script), model=_relative(model_spec), targets=jsonable(targets or {}),
                fs=1.0 / controller.dt)
    if model.integrating().size:   # the scan's feedforward needs the rigid gain
        meta["rigid_gain"] = np.asarray(rigid_gain(model)).tolist()
    if specification:
        spec = specification.to_dict() if hasattr(specification, "to_dict") else specification
        meta["specification"] = jsonable(spec)
    if verdicts:
        meta["design_verdicts"] = jsonable([v.to_dict() for v in verdicts])
    if predicted:
        meta["predicted"] = jsonable(predicted)
    return save_controller(path, controller, meta)


def _relative(path) -> str:
    """A path relative to the working directory when it lies below it (file names stay portable)."""
    text = str(path)
    try:
        p = Path(text)
        if p.is_absolute():
            return str(p.relative_to(Path.cwd()))
    except (ValueError, OSError):
        pass
    return text


def run_design(module, model: ModalModel, targets: dict) -> dict:
    """``module.design_report(model, **targets)`` when the design has one, else ``{"controller":
    module.design(model, **targets), "targets": targets}``; a rejected keyword becomes a
    :class:`ControllerError` naming the targets."""
    fn = getattr(module, "design_report", None)
    try:
        if callable(fn):
            out = dict(fn(model, **targets))
        else:
            out = {"controller": module.design(model, **targets), "targets": dict(targets)}
    except TypeError as exc:
        raise ControllerError(f"--target: the design rejected the targets {sorted(targets)} ({exc})") from exc
    if not isinstance(out.get("controller"), LinearController):
        raise ControllerError(f"design: expected a LinearController from the design, got "
                              f"{type(out.get('controller')).__name__}")
    return out


def script_main(design: Callable[..., LinearController], description: str, argv=None, *, script: str = "",
                design_report: Callable[..., dict] | None = None) -> int:
    """Command line of a design script: ``--model MODEL.npz --out C.npz [--target K=V ...]``.

    ``script`` (the script's ``__file__``) is recorded in the controller file's metadata; with
    ``design_report`` (returning ``{"controller", "targets", "specification", "predicted"}``)
    the verifiable targets are stored too. The controller runs at the model file's rate unless
    ``--target fs=...`` is given.
    """
    p = argparse.ArgumentParser(description=description)
    p.add_argument("--model", default="paper", help="fitted model file (workbench fit) or 'paper' (default)")
    p.add_argument("--out", required=True, help="controller file to write (.npz, workbench.controller/1)")
    p.add_argument("--target", action="append", default=[], metavar="KEY=VALUE",
                   help="design target passed to design() (repeatable), e.g. crossover_hz=150")
    args = p.parse_args(argv)
    try:
        model, meta = load_design_model_file(args.model)
        targets = parse_targets(args.target)
        if "fs" not in targets and model_rate(meta):
            targets["fs"] = model_rate(meta)
        if design_report is not None:
            out = run_design(types.SimpleNamespace(design=design, design_report=design_report), model, targets)
        else:
            out = run_design(types.SimpleNamespace(design=design), model, targets)
        K = out["controller"]
        write_design(args.out, K, model, script=script or description, model_spec=args.model,
                     targets=out.get("targets", targets), specification=out.get("specification"),
                     predicted=out.get("predicted"), verdicts=out.get("verdicts"))
    except WorkbenchError as exc:
        print(f"{p.prog}: error: {exc}", file=sys.stderr)
        return 2
    print(f"{K.name}: {K.n_states} states; wrote {args.out}")
    return 0
