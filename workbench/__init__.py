"""workbench: modal modeling and control design for precision motion systems.

The front door: ``import workbench as wb`` gives the whole pipeline::

    stage -> experiment -> FRF -> identify -> modal -> fit -> design -> loop metrics

=========================  =====================================================================
``wb.Stage``               the simulated stage (the paper's by default) and its effects
                           (``wb.effects``)
``wb.run_experiment``      a closed-loop multisine experiment (``wb.ExperimentConfig``) -> Dataset
``wb.load_dataset``,       dataset files (``workbench.dataset/1``: NPZ, MAT, CSV)
``wb.save_dataset``
``wb.estimate_frf``        the nonparametric MIMO FRF with its variance
``wb.identify_ort``        closed-loop ORT subspace identification -> ``Identified``
``wb.to_modal``            any state-space model in the paper's modal form -> ``ModalConversion``
``wb.fit_dataset``         dataset -> fitted modal model (identify, modal form, default start,
                           the two CasADi fits) -> ``DatasetFit`` (``.model``, ``.result``)
``wb.load_model``,         model files (``workbench.model/1``; modal models keep their modal
``wb.save_model``          parameters and standard deviations)
``wb.design``              a built-in design (``"baseline"``, ``"pole_placement"``) or a design
                           script by path, on a model -> ``LinearController``
``wb.loop_metrics``        the loop closed on the stage: crossovers, ``||S||inf``, damping, ...
``wb.run_case``            all of it at once: a ``wb.Case`` (experiment or dataset -> fit ->
                           design -> validation, each step optional) -> ``CaseResult``
``wb.to_control``,         python-control both ways
``wb.from_control``
=========================  =====================================================================

The modules behind it form layers that only import downwards (``README.md``, "Layout";
``docs/architecture.md``); this package root is not imported by any of them.

Examples
--------
>>> import workbench as wb
>>> K = wb.design("baseline", wb.paper_model(), bandwidth_hz=60.0)
>>> m = wb.loop_metrics(wb.Stage(), K, 10_000.0)
>>> bool(m.stable), K.name
(True, 'baseline 60 Hz')
"""

# ``wb.fit`` and ``wb.identify`` are the subpackages (``import workbench.fit.start`` works after
# ``import workbench as wb``); calling them still runs ``fit_dataset`` / ``identify_ort`` with a
# DeprecationWarning for one release.
from . import effects, fit, identify
from .analysis import LoopMetrics, loop_metrics
from .case import Case, CaseResult, run_case
from .data import Dataset, load_dataset, save_dataset
from .designs import design
from .errors import (
    ConfigError,
    ControllerError,
    DatasetError,
    FitError,
    IdentificationError,
    ModalError,
    ModelError,
    WorkbenchError,
)
from .experiment import ExperimentConfig, run_experiment
from .fit import DatasetFit, FitResult, fit_dataset, load_model, save_model
from .frf import FRF, estimate_frf
from .identify import Identified, identify_ort
from .interop import from_control, to_control
from .modal import ModalConversion, to_modal
from .models import Controller, LinearController, ModalModel, StateSpaceModel, paper_model
from .stage import Stage

__all__ = [
    # the pipeline
    "Stage", "effects", "fit", "identify", "ExperimentConfig", "run_experiment", "load_dataset", "save_dataset",
    "estimate_frf", "identify_ort", "to_modal", "fit_dataset", "load_model", "save_model", "design", "loop_metrics",
    "to_control", "from_control", "paper_model", "Case", "run_case",
    # what it passes along
    "Dataset", "FRF", "Identified", "ModalConversion", "DatasetFit", "FitResult", "StateSpaceModel", "ModalModel",
    "Controller", "LinearController", "LoopMetrics", "CaseResult",
    # errors
    "WorkbenchError", "ConfigError", "DatasetError", "ModelError", "IdentificationError", "ModalError", "FitError",
    "ControllerError",
]
__version__ = "0.1.0"
