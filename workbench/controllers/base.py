"""The controller types, re-exported from the model layer (:mod:`workbench.models`).

A controller is a discrete state-space model: :class:`~workbench.models.LinearController`
(``x+ = Ak x + Bk e``, ``u = Ck x + Dk e``, feedback sign inside) is a
:class:`~workbench.models.StateSpaceModel` and one implementation of the
:class:`~workbench.models.Controller` protocol (``reset`` / ``step``). The loop convention
(``docs/controller.md``): the ``u`` computed from ``y`` at sample ``k`` is applied from
sample ``k + 1`` (one sample of computation delay, held by the zero-order hold). With a
setpoint ``r`` the controller is fed ``y - r``.
"""

from __future__ import annotations

from ..models import Controller, LinearController

__all__ = ["Controller", "LinearController"]
