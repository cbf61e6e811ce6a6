"""Structured modal fits: the paper's modal model as a CasADi graph, fitted to data.

``structure`` builds the symbolic model (:class:`ModalStructure`); ``fitting`` fits it to a
subspace estimate and refines it on the nonparametric FRF (:func:`fit_modal`).
"""

from .fitting import (FitReport, FitResult, FitSettings, FitWarning, ResponseProblem, fit_modal, fit_to_frf,
                      fit_to_model, relative_frf_error)
from .structure import ModalStructure, ParameterBlock, StructureOptions

__all__ = [
    "ModalStructure", "ParameterBlock", "StructureOptions", "FitSettings", "FitReport", "FitResult",
    "FitWarning", "ResponseProblem", "fit_modal", "fit_to_frf", "fit_to_model", "relative_frf_error",
]
