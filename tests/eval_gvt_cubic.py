"""The ground-vibration record with a cubic mount (tests/gvt_record.py) over a range of strengths.

Run once (not collected by pytest)::

    PYTHONPATH=. python tests/eval_gvt_cubic.py [--periods 7] [--strengths 1e2,3e2,1e3,...]

For every cubic stiffness ``k3`` (N/m^3, the spring ``k3 x^3`` between the mount DOF and the
ground) it prints the distortion level of the record (the rms of the steady-state difference
between the accelerations with and without the spring, noise-free, relative to the linear
response's rms; and the same on the excited lines of the averaged period against the noise
left there) and what ``identify`` and ``fit`` (CLI, default options, the column names and the
period given) make of it: exit codes, the largest frequency and damping error of the six modes,
and whether the fit says it is consistent. ``docs/fit.md`` quotes the table; the fast check at
one strength is in ``tests/test_real_records.py``.
"""

from __future__ import annotations

import argparse
import json
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))

import gvt_record  # noqa: E402
from cli_run import run  # noqa: E402

COLUMNS = ["--open-loop", "--inputs", "force", "--outputs", "acc1,acc2,acc3", "--period", str(gvt_record.PERIOD)]


def distortion(k3: float, periods: int, seed: int = 0) -> tuple[float, float]:
    """Relative rms distortion of the steady-state accelerations (noise-free), and its power on the
    excited lines of the averaged period over the noise power left there (the record's 1 % noise)."""
    lin = gvt_record.record(periods, cubic=0.0, noise=0.0, seed=seed)["acc"]
    nl = gvt_record.record(periods, cubic=k3, noise=0.0, seed=seed)["acc"]
    P = gvt_record.PERIOD
    d = (nl - lin)[P:]
    rel = float(np.sqrt(np.mean(d**2) / np.mean(lin[P:] ** 2)))
    # the excited lines of the averaged steady-state periods
    D = np.fft.rfft(d.reshape(periods - 1, P, 3).mean(axis=0), axis=0)
    k = np.arange(int(np.ceil(gvt_record.BAND_HZ[0] * P / gvt_record.FS)),
                  int(np.floor(gvt_record.BAND_HZ[1] * P / gvt_record.FS)) + 1)
    noise_var = (0.01**2) * np.mean(lin[P:] ** 2, axis=0) * P / (periods - 1)  # per line, averaged periods
    return rel, float(np.mean(np.abs(D[k]) ** 2 / noise_var[None, :]))


def chain(csv: Path, d: Path) -> dict:
    code_i, out_i, err_i = run("identify", csv, *COLUMNS, "--out", d / "id.npz", "--json")
    code_f, out_f, err_f = run("fit", csv, *COLUMNS, "--out", d / "fit.npz", "--json", "--quiet")
    fit = json.loads(out_f) if code_f in (0, 1) else {"error": err_f.strip()}
    return {"identify": code_i, "identify_order": json.loads(out_i)["order"] if code_i == 0 else None,
            "fit": code_f, **fit}


def mode_errors(fit: dict) -> tuple[float, float]:
    flex = [m for m in fit.get("modes", []) if m["kind"] == "flexible"]
    if not flex:
        return float("nan"), float("nan")
    df, dz = 0.0, 0.0
    for f0, z0 in gvt_record.true_modes():
        m = min(flex, key=lambda m: abs(m["frequency_hz"] - f0))
        df, dz = max(df, abs(m["frequency_hz"] / f0 - 1)), max(dz, abs(m["damping_ratio"] / z0 - 1))
    return df, dz


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--periods", type=int, default=7)
    p.add_argument("--strengths", default="0,1e2,3e2,1e3,3e3,1e4,3e4,1e5")
    p.add_argument("--seed", type=int, default=0)
    a = p.parse_args(argv)
    print("| k3 [N/m^3] | distortion [% rms] | distortion / noise on the lines | identify | fit | "
          "largest f error | largest zeta error | consistent (cost/dof, p) | seconds |")
    print("|---:|---:|---:|---|---|---:|---:|---|---:|")
    with tempfile.TemporaryDirectory() as tmp:
        for k3 in (float(s) for s in a.strengths.split(",")):
            t0 = time.perf_counter()
            rel, ratio = distortion(k3, a.periods, a.seed) if k3 else (0.0, 0.0)
            d = Path(tmp) / f"k{k3:g}"
            d.mkdir()
            csv = gvt_record.write_csv(d / "record.csv", gvt_record.record(a.periods, cubic=k3, seed=a.seed))
            r = chain(csv, d)
            df, dz = mode_errors(r)
            cpd, pv = (float("nan") if r.get(k) is None else r[k] for k in ("cost_per_dof", "p_value"))
            cons = f"{r.get('consistent')} ({cpd:.3g}, {pv:.2g})" if "consistent" in r else r.get("error", "")[:60]
            print(f"| {k3:g} | {100 * rel:.3f} | {ratio:.3g} | exit {r['identify']}, order {r['identify_order']} "
                  f"| exit {r['fit']}, {r.get('status', '')} | {100 * df:.3f} % | {100 * dz:.1f} % | {cons} "
                  f"| {time.perf_counter() - t0:.0f} |", flush=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
