"""The gap workflow: where simulation and measurement disagree, which effect is missing, and
the model with it added (``docs/gap.md``).

>>> from workbench.gap import find_gap, EFFECT_NAMES
>>> EFFECT_NAMES[-1]
'none'
"""

from .candidates import LINEAR_EFFECTS, Candidate, linear_candidates, stage_response
from .check import FinalCheck, final_check, plausibility
from .levels import LEVEL_EFFECTS, LevelComparison, compare_levels
from .lines import GapLines, relative_rms
from .nonlinear import NONLINEAR_EFFECTS, lattice_step, nonlinear_analysis
from .residuals import ResidualAnalysis, residual_analysis
from .workflow import CANDIDATE_NAMES, EFFECT_NAMES, Finding, GapResult, GapSettings, find_gap

__all__ = ["find_gap", "GapSettings", "GapResult", "Finding", "EFFECT_NAMES", "CANDIDATE_NAMES", "FinalCheck",
           "final_check", "plausibility", "LINEAR_EFFECTS", "NONLINEAR_EFFECTS", "GapLines", "relative_rms",
           "ResidualAnalysis", "residual_analysis", "Candidate", "linear_candidates", "stage_response", "lattice_step",
           "nonlinear_analysis", "compare_levels", "LevelComparison", "LEVEL_EFFECTS"]
