"""Structured modal fits: the paper's modal model as a CasADi graph, fitted to data.

Layer 9 (above modal analysis, below loop analysis and the designs). ``structure`` builds the
symbolic model (:class:`ModalStructure`); ``fitting`` fits it to a subspace estimate and
refines it on the nonparametric FRF (:func:`fit_modal`); ``start`` makes the starting model
(:func:`default_start`, :func:`starting_model`); ``dataset`` is the one identify -> modal ->
fit orchestration (:func:`fit_dataset`); ``files`` reads and writes fitted-model files.
"""

from .._deprecation import callable_package
from .dataset import DatasetFit, fit_dataset, fit_summary, frf_errors
from .files import load_fitted_model, load_model, modal_std_arrays, save_fitted_model, save_model
from .fitting import (
    FitReport,
    FitResult,
    FitSettings,
    FitWarning,
    ResponseProblem,
    fit_modal,
    fit_to_frf,
    fit_to_model,
    relative_frf_error,
    subspace_fit_grid,
)
from .start import default_start, starting_model
from .structure import ModalStructure, ParameterBlock, StructureOptions

callable_package(__name__, fit_dataset, "workbench.fit", "workbench.fit_dataset")

__all__ = [
    "ModalStructure", "ParameterBlock", "StructureOptions", "FitSettings", "FitReport", "FitResult",
    "FitWarning", "ResponseProblem", "fit_modal", "fit_to_frf", "fit_to_model", "relative_frf_error",
    "subspace_fit_grid", "default_start", "starting_model", "DatasetFit", "fit_dataset", "frf_errors",
    "fit_summary", "save_fitted_model", "load_fitted_model", "modal_std_arrays", "save_model", "load_model",
]
