"""Modal analysis: conversion of any state-space model to the paper's modal model, per-mode
controllability and observability, the modal table.

Pipeline position: identify -> **modal** -> fit. Figures are in :mod:`workbench.plots.modal`.
"""

from .conversion import ModalConversion, ModalWarning, default_grid, to_modal
from .criteria import Criteria, modal_criteria, pbh_tests
from .table import add_modal_section, modal_dict, modal_table

__all__ = ["ModalConversion", "ModalWarning", "default_grid", "to_modal", "Criteria", "modal_criteria",
           "pbh_tests", "add_modal_section", "modal_dict", "modal_table"]
