"""The demo pipeline: a sequence of small steps that share one :class:`DemoState`.

Layer 15 (above everything it runs, below the command line). Each step is a function
``step(state) -> None`` that reads what earlier steps left in the state, adds its results (and
a report section) and returns. :data:`DEMO_STEPS` lists them in order: the experiment, the fit
(the steps of :func:`workbench.case.run_case`, the orchestration the sweep and the tests run),
one report step per result the fit produced (:mod:`.model`), the controllers (the designs
shipped in :mod:`workbench.designs`), the MPC with its bounded scan, the gap workflow
(:mod:`.control`) and the report (:mod:`.run`). Other steps go before :func:`step_write_report`::

    steps = DEMO_STEPS[:-1] + (my_step,) + DEMO_STEPS[-1:]
    run_demo("out/demo", steps=steps)
"""

from .control import GAP_DEMO_EFFECT, MPC_SEARCH_EVALUATIONS, step_control, step_gap, step_mpc
from .model import step_experiment, step_fit, step_fit_dataset, step_frf, step_identify, step_modal
from .run import DEMO_STEPS, demo_summary, run_demo, step_write_report
from .state import DemoState, frf_quality

__all__ = ["DemoState", "DEMO_STEPS", "run_demo", "step_experiment", "step_fit_dataset", "step_frf", "step_identify",
           "step_modal", "step_fit", "step_control", "step_mpc", "step_gap", "step_write_report", "frf_quality",
           "demo_summary", "MPC_SEARCH_EVALUATIONS", "GAP_DEMO_EFFECT"]
