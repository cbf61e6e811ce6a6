"""The design layer: controller design methods, controller files and design scripts.

Layer 11 (above the loop analysis, which evaluates what is designed here). The controller
types live in the model layer (:class:`LinearController` is re-exported here), the baseline law
in :mod:`workbench.baseline` (the experiment's default loop; re-exported by
:mod:`workbench.controllers.baseline`); pole placement, the modal MPC
(:mod:`workbench.controllers.mpc`, its QPs in :mod:`~workbench.controllers.mpc_qp`, bounded
loops in :mod:`~workbench.controllers.saturation`), controller files and design scripts are
here; the designs shipped with the package are in :mod:`workbench.designs`.
"""

from .base import LinearController
from .baseline import baseline_controller, rigid_gain
from .files import load_controller, load_controller_file, save_controller
from .mpc import ModalMPC, MPCWeights, load_mpc, modal_mpc, mpc_design
from .pole_placement import PolePlacementDesign, pole_placement, pole_placement_design

__all__ = ["LinearController", "baseline_controller", "rigid_gain", "pole_placement", "pole_placement_design",
           "PolePlacementDesign", "save_controller", "load_controller", "load_controller_file", "ModalMPC",
           "MPCWeights", "modal_mpc", "mpc_design", "load_mpc"]
