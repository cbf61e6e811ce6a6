"""workbench: modal modeling and control design for precision motion systems.

Pipeline: stage -> experiment -> data -> identify -> modal -> fit -> controllers ->
simulate -> analysis, with plots, report and cli at the edge.
"""

from .errors import WorkbenchError
from .models import ModalModel, StateSpaceModel, paper_model
from .stage import Stage

__all__ = ["WorkbenchError", "ModalModel", "StateSpaceModel", "Stage", "paper_model"]
__version__ = "0.1.0"
