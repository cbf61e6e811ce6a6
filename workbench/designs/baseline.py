"""Baseline design: rigid-body decoupling, per-axis PID-lead and a low-pass, one bandwidth.

``design(model, **targets)`` returns the controller; run as a module::

    python -m workbench.designs.baseline --model MODEL.npz --out baseline.npz [--target bandwidth_hz=80]
    python -m workbench.designs.baseline --model MODEL.npz --search     # highest bandwidth, as JSON

The default bandwidth (80 Hz) sits just below the highest crossover at which this loop shape
keeps ``||S||inf <= 6 dB`` on the simulated stage (about 88 Hz with one sample of computation
delay, found by :func:`workbench.analysis.search_bandwidth`; see ``docs/controller.md``):
above it the lightly damped 918 / 1031 Hz modes, which this controller does not see, push
the sensitivity peak up and finally destabilise the loop.
"""

from __future__ import annotations

import json
import sys
from collections.abc import Callable

from ..controllers.base import LinearController
from ..controllers.baseline import baseline_controller
from ..controllers.scripts import load_design_model, script_main
from ..models import ModalModel

__all__ = ["SHAPE", "design", "search", "main"]

#: Loop shape tuned once on the paper's stage (lead 4, integrator at wc/10, low-pass at 6 wc).
SHAPE = dict(lead_ratio=4.0, integral_ratio=10.0, lowpass_ratio=6.0, lowpass_damping=0.7)

DESCRIPTION = ("baseline (decoupling + PID-lead + low-pass); --search: highest bandwidth "
               "with ||S||inf <= 6 dB on the stage")


def design(model: ModalModel, *, fs: float = 10_000.0, bandwidth_hz: float = 80.0, **shape) -> LinearController:
    """Baseline controller for ``model`` at ``fs`` with crossover ``bandwidth_hz``."""
    return baseline_controller(model, fs, bandwidth_hz, **{**SHAPE, **shape})


def search(model: ModalModel, *, fs: float = 10_000.0, s_max_db: float = 6.0,
           design: Callable[..., LinearController] = design) -> dict:
    """Highest bandwidth of this loop shape with ``||S||inf <= s_max_db`` on the simulated stage
    (``design`` a function like :func:`design` taking ``fs`` and ``bandwidth_hz``)."""
    from ..analysis import search_bandwidth
    from ..stage import Stage

    res = search_bandwidth(lambda bw: design(model, fs=fs, bandwidth_hz=bw), Stage(), fs, s_max_db=s_max_db,
                           lo=40.0, step=10.0, tol=0.25)
    return dict(bandwidth_hz=res.parameter, crossover_hz=res.metrics.to_dict()["crossover_hz"],
                S_peak_db=res.metrics.S_peak_db, SG_peak_db=res.metrics.to_dict()["SG_peak_db"])


def main(argv=None, *, design: Callable[..., LinearController] = design, script: str = __file__) -> int:
    """``--search`` prints the bandwidth search as JSON; otherwise design and save."""
    argv = list(sys.argv[1:] if argv is None else argv)
    if "--search" in argv:
        argv.remove("--search")
        spec = argv[argv.index("--model") + 1] if "--model" in argv else "paper"
        print(json.dumps(search(load_design_model(spec), design=design), indent=2))
        return 0
    return script_main(design, DESCRIPTION, argv, script=script)


if __name__ == "__main__":
    sys.exit(main())
