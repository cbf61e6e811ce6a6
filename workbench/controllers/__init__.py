"""Controllers: one protocol (:class:`LinearController`) and the design methods built on it."""

from .base import LinearController
from .baseline import baseline_controller

__all__ = ["LinearController", "baseline_controller"]
