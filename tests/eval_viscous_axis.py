"""How honest the mass and viscous pole of the positioning axis are, over noise realizations.

Runs ``workbench identify -> fit`` with default options (as ``tests/test_measured_excitation.py``
does for seed 0) on the closed-loop positioning axis of ``tests/positioning_axis.py`` (simulated
with scipy, independent of the workbench) for seeds 0..N-1 and reports, for the mass
(``1 / b`` of the viscous mode) and its real pole, the largest relative error, the fraction of
seeds with the truth within 2 reported standard deviations and the rms z-score (1 for exact
standard deviations). Not collected by pytest; run ``python tests/eval_viscous_axis.py [N]``
(results in ``docs/fit.md``).
"""

from __future__ import annotations

import contextlib
import io
import json
import sys
import tempfile
import warnings
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))

import positioning_axis as axis  # noqa: E402

from workbench.cli import main  # noqa: E402

ARGS = ("--inputs", "force", "--outputs", "position", "--references", "setpoint", "--r-entry", "reference")


def _run(*argv) -> dict:
    out = io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(io.StringIO()), warnings.catch_warnings():
        warnings.simplefilter("ignore")
        code = main([str(a) for a in argv] + ["--json"])
    if code != 0:
        raise RuntimeError(f"{argv[0]} exited {code}")
    return json.loads(out.getvalue())


def one(seed: int, d: Path) -> dict:
    csv = axis.write_csv(d / f"axis{seed}.csv", seed=seed)
    ident = _run("identify", csv, *ARGS, "--out", d / "id.npz")
    fit = _run("fit", csv, *ARGS, "--from", d / "id.npz", "--out", d / "fit.npz")
    mode = fit["modes"][0]
    b, b_std = fit["rigid_b"][0][0], fit["rigid_b_std"][0][0]
    return dict(seed=seed, kind=mode["kind"], method=ident["method"], converged=fit["converged"],
                mass=1 / b, mass_std=b_std / b**2, pole_hz=mode["frequency_hz"], pole_std=mode["frequency_hz_std"])


def main_eval(n: int = 20) -> None:
    with tempfile.TemporaryDirectory() as tmp:
        rows = [one(s, Path(tmp)) for s in range(n)]
    kinds = sorted({r["kind"] for r in rows})
    print(f"{n} seeds: kinds {kinds}, methods {sorted({r['method'] for r in rows})}, "
          f"converged {sum(r['converged'] for r in rows)}/{n}")
    for key, std, true in (("mass", "mass_std", axis.MASS), ("pole_hz", "pole_std", axis.POLE_HZ)):
        v = np.array([r[key] for r in rows])
        s = np.array([r[std] for r in rows])
        z = (v - true) / s
        print(f"{key}: true {true:g}, mean {v.mean():.5g}, largest relative error {np.max(np.abs(v / true - 1)):.2%}, "
              f"median std {np.median(s / true):.2%} of the value, within 2 std {np.mean(np.abs(z) <= 2):.2f}, "
              f"largest |z| {np.max(np.abs(z)):.2f}, rms z {np.sqrt(np.mean(z**2)):.2f}")


if __name__ == "__main__":
    main_eval(int(sys.argv[1]) if len(sys.argv) > 1 else 20)
