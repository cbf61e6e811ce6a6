"""Modal analysis: conversion of any state-space model to the paper's modal model, per-mode
controllability and observability, the modal table.

Layer 8: identify -> **modal** -> fit. No figures here: they are in :mod:`workbench.plots.modal`, the
report section in :func:`workbench.sections.add_modal_section`.
"""

from .conversion import LIGHT_DAMPING, ModalConversion, ModalWarning, default_grid, to_modal
from .criteria import Criteria, modal_criteria, pbh_tests
from .table import band_note, modal_dict, modal_table, mode_columns, verdict_notes

__all__ = ["LIGHT_DAMPING", "ModalConversion", "ModalWarning", "default_grid", "to_modal", "Criteria", "modal_criteria",
           "pbh_tests", "modal_dict", "modal_table", "mode_columns", "verdict_notes", "band_note"]
