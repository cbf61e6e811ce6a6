"""Baseline controller for design scripts: rigid-body decoupling plus per-axis PID-lead.

The law itself lives in :mod:`workbench.baseline` (below the experiment, which closes its
default loop with it); this module is its place in the design layer.
"""

from ..baseline import baseline_controller, rigid_gain

__all__ = ["baseline_controller", "rigid_gain"]
