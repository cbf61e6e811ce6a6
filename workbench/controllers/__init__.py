"""Controllers: one protocol (:class:`LinearController`) and the design methods built on it."""

from .base import LinearController
from .baseline import baseline_controller, rigid_gain
from .files import load_controller, load_controller_file, save_controller
from .pole_placement import PolePlacementDesign, pole_placement, pole_placement_design

__all__ = ["LinearController", "baseline_controller", "rigid_gain", "pole_placement", "pole_placement_design",
           "PolePlacementDesign", "save_controller", "load_controller", "load_controller_file"]
