"""The ground-vibration record (tests/gvt_record.py) through ``identify -> modal -> fit -> gap``.

Run once (not collected by pytest): ``python tests/eval_gvt_record.py [--periods 9] [--cubic 1e3]``.
For the linear structure and the same structure with a cubic spring at one mount, it writes the
CSV as a logger does, runs the four commands with default options (only the column names and
the period given) and prints, per record: each command's exit code and time, the fitted modes
against the structure's (frequency and damping errors), rigid modes, convergence and the
self-check, and the effects the gap search names. ``docs/fit.md`` quotes its results.
"""

from __future__ import annotations

import argparse
import contextlib
import io
import json
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))

import gvt_record  # noqa: E402

from workbench.cli import main  # noqa: E402

COLUMNS = ["--open-loop", "--inputs", "force", "--outputs", "acc1,acc2,acc3", "--period", str(gvt_record.PERIOD)]


def run(*args) -> tuple[int, str, str, float]:
    out, err = io.StringIO(), io.StringIO()
    t0 = time.perf_counter()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        code = main([str(a) for a in args])
    return code, out.getvalue(), err.getvalue(), time.perf_counter() - t0


def chain(csv: Path, d: Path) -> dict:
    """The four commands on ``csv``; what each returned."""
    res: dict = {}
    code, out, err, s = run("identify", csv, *COLUMNS, "--out", d / "id.npz", "--json")
    res["identify"] = {**(json.loads(out) if code == 0 else {"error": err}), "code": code, "wall": s}
    code, out, err, s = run("modal", d / "id.npz", "--json")
    res["modal"] = {"code": code, "wall": s, "error": err if code else ""}
    code, out, err, s = run("fit", csv, *COLUMNS, "--out", d / "fit.npz", "--json", "--quiet")
    res["fit"] = {**(json.loads(out) if code in (0, 1) else {"error": err}), "code": code, "wall": s}
    code, out, err, s = run("gap", csv, *COLUMNS, "--model", d / "fit.npz", "--json")
    res["gap"] = {**(json.loads(out) if code == 0 else {"error": err}), "code": code, "wall": s}
    return res


def modes_against_truth(fit: dict) -> list[tuple[str, float, float]]:
    """``(name, frequency error, damping error)`` (relative) of each true mode's nearest fitted mode."""
    flex = [m for m in fit["modes"] if m["kind"] == "flexible"]
    out = []
    for f0, z0 in gvt_record.true_modes():
        m = min(flex, key=lambda m: abs(m["frequency_hz"] - f0))
        out.append((m["name"], m["frequency_hz"] / f0 - 1, m["damping_ratio"] / z0 - 1))
    return out


def report(name: str, res: dict) -> None:
    print(f"\n## {name}")
    for step in ("identify", "modal", "fit", "gap"):
        r = res[step]
        print(f"- {step}: exit {r['code']}, {r['wall']:.1f} s" + (f", {r['error'].strip()}" if r.get("error") else ""))
    ident, fit, gap = res["identify"], res["fit"], res["gap"]
    if "modes" in ident:
        flex = [m for m in ident["modes"] if m["kind"] == "flexible"]
        print(f"- identify: order {ident['order']}, {len(flex)} flexible, "
              f"{sum(m['kind'] == 'rigid' for m in ident['modes'])} rigid; "
              f"rigid tolerance {ident['rigid_tol_hz']:.3g} Hz")
    if "modes" in fit:
        print(f"- fit: {fit['status']}, consistent {fit['consistent']}, cost/dof {fit['cost_per_dof']:.3g}, "
              f"p {fit['p_value']:.3g}; rigid modes {sum(m['kind'] == 'rigid' for m in fit['modes'])}, "
              f"flexible {sum(m['kind'] == 'flexible' for m in fit['modes'])}")
        print("| true f [Hz] | true zeta | mode | f error | zeta error |\n|---|---|---|---|---|")
        for (f0, z0), (m, df, dz) in zip(gvt_record.true_modes(), modes_against_truth(fit)):
            print(f"| {f0:.3f} | {z0:.4f} | {m} | {100 * df:+.3f} % | {100 * dz:+.1f} % |")
    if "effects" in gap:
        print(f"- gap: effects {gap['effects'] or 'none'}; normalised residual "
              f"{gap['gap_before']['normalised_residual']:.3g} -> {gap['gap_after']['normalised_residual']:.3g}")


def main_eval(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--periods", type=int, default=9)
    p.add_argument("--cubic", type=float, default=1e3, help="cubic mount stiffness (N/m^3)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--nonlinear-only", action="store_true", help="only the record with the cubic mount")
    p.add_argument("--order", type=int, default=None,
                   help="also fit each record with this subspace order (e.g. 12, the structure's)")
    a = p.parse_args(argv)
    with tempfile.TemporaryDirectory() as tmp:
        records = [("linear", 0.0), (f"cubic spring {a.cubic:g} N/m^3 at mount {gvt_record.MOUNT_DOF}", a.cubic)]
        for name, cubic in records[1:] if a.nonlinear_only else records:
            d = Path(tmp) / ("nl" if cubic else "lin")
            d.mkdir()
            t0 = time.perf_counter()
            csv = gvt_record.write_csv(d / "record.csv", gvt_record.record(a.periods, cubic=cubic, seed=a.seed))
            print(f"\n(simulated {a.periods} periods in {time.perf_counter() - t0:.1f} s)")
            report(name, chain(csv, d))
            if a.order:
                code, out, err, s = run("fit", csv, *COLUMNS, "--order", a.order, "--out", d / "fo.npz", "--json",
                                        "--quiet")
                fit = {**(json.loads(out) if code in (0, 1) else {"error": err}), "code": code, "wall": s}
                print(f"\n### {name}: fit --order {a.order}: exit {code}, {s:.1f} s")
                if "modes" in fit:
                    print(f"- {fit['status']}, consistent {fit['consistent']}, cost/dof {fit['cost_per_dof']:.3g}")
                    for (f0, z0), (m, df, dz) in zip(gvt_record.true_modes(), modes_against_truth(fit)):
                        print(f"| {f0:.3f} | {z0:.4f} | {m} | {100 * df:+.3f} % | {100 * dz:+.1f} % |")
    return 0


if __name__ == "__main__":
    sys.exit(main_eval())
