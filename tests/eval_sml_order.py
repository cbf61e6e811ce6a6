"""An MDL / BIC order criterion on the SML cost of periodic data, measured (not used by identify).

Run once (not collected by pytest)::

    PYTHONPATH=. python tests/eval_sml_order.py [--records stage,gvt,two_modes] [--max-order 40]

For each periodic record the subspace step of ``identify_ort`` (its periodic projection, horizon
and weighting) gives the model of every order ``n``; at the excited lines of the averaged period
the SML cost of that model is

    V(n) = sum_k sum_e |L_k^-1 (Y_k,e - G_n(z_k) U_k,e)|^2,   L_k L_k^H = [I, -G_n] C_Z,k [I, -G_n]^H

(``C_Z,k`` the covariance of the noise left in the averaged ``[Y; U]`` at line ``k``, from the
period-to-period spread; ``workbench.fit.sml.whitened``), against its expectation at the true
model, ``(nu / (nu - l)) (K E l - n_theta / 2)`` (``workbench.fit.sml.cost_moments``). The
criteria: ``MDL(n) = V(n) + (n_theta / 2) ln(2 K E l)`` and ``BIC(n) = 2 V(n) + n_theta ln(2 K E l)``
(the same minimiser), ``n_theta = n (m + l) + m l`` the real parameters of a state-space model of
order ``n`` up to a change of basis. Printed per order: ``V / E[V]``, MDL, and the orders each
criterion picks. The subspace estimate of an order is not the minimiser of ``V`` for that order,
so ``V(n)`` of the true order sits above its expectation wherever the data determine the model
better than the subspace step does; the script shows how far.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))

from workbench.fit.sml import cost_moments, whitened  # noqa: E402
from workbench.identify._core import IdentifySettings, _horizon_for, _periodic_data, _read  # noqa: E402
from workbench.identify._subspace import model_of_order, subspace_svd  # noqa: E402


def records(names):
    """``(name, dataset, true order)``."""
    out = []
    if "stage" in names:
        from workbench.experiment import run_experiment

        out.append(("paper stage (run_experiment(rng=0))", run_experiment(rng=0), 16))
    if "gvt" in names:
        import gvt_record

        from workbench.data import Dataset

        rec = gvt_record.record(8, seed=0)  # the first period a transient, detected and dropped
        f = rec["force"][:, None]
        out.append(("ground-vibration record (linear, 8 periods, the first a transient)",
                    Dataset(fs=gvt_record.FS, r=f, u=f, y=rec["acc"], period=gvt_record.PERIOD, r_entry="input"), 12))
    if "two_modes" in names:
        import test_real_records as trr

        from workbench.data import Dataset

        u, y = trr.small_record(8, seed=3, noise=1e-2)
        out.append(("two modes, two displacements (1 kHz, 8 periods, 1 % noise)",
                    Dataset(fs=trr.FS, r=u[trr.PERIOD:], u=u[trr.PERIOD:], y=y[trr.PERIOD:], period=trr.PERIOD,
                            r_entry="input"), 4))
    return out


def sml_costs(ds, max_order: int):
    settings = IdentifySettings()
    sig = _read(ds)
    i, _ = _horizon_for(sig, "periodic", settings)
    prep = _periodic_data(sig, i, settings)
    data = prep.data
    ex = data.excited
    E, K, m = ex.U.shape
    l = ex.Y.shape[2]
    P = int(prep.diagnostics.get("periods_averaged", 1))
    nu = E * (P - 1)
    C = ex.noise  # (K, m + l, m + l) of the averaged [U; Y]
    perm = np.r_[m : m + l, 0:m]
    Cz = C[:, perm][:, :, perm]  # [Y; U]
    Y = ex.Y.transpose(1, 2, 0)  # (K, l, E)
    U = ex.U.transpose(1, 2, 0)
    svd = subspace_svd(data, fs=sig.fs, horizon=i, weighting=settings.weighting)
    f_hz = ex.lines * sig.fs / ex.period
    rows = []
    for n in range(1, min(max_order, svd.n_max) + 1):
        model = model_of_order(svd, n, feedthrough=True, bd_weighting="relative").model
        G = model.frequency_response(f_hz)  # (K, l, m)
        try:
            r = whitened(G, Y, U, Cz, 1)
        except Exception:
            rows.append((n, np.nan, np.nan, np.nan))
            continue
        V = float(np.sum(np.abs(r) ** 2))
        n_theta = n * (m + l) + m * l
        mean, _ = cost_moments(nu, l, E, K, n_theta)
        N = 2 * K * E * l
        rows.append((n, V, V / mean, V + 0.5 * n_theta * np.log(N)))
    return rows, {"lines": K, "experiments": E, "outputs": l, "inputs": m, "nu": nu, "horizon": i}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--records", default="stage,gvt,two_modes")
    ap.add_argument("--max-order", type=int, default=40)
    a = ap.parse_args(argv)
    for name, ds, n_true in records(a.records.split(",")):
        rows, info = sml_costs(ds, a.max_order)
        ok = [r for r in rows if np.isfinite(r[3])]
        n_mdl = min(ok, key=lambda r: r[3])[0]
        print(f"\n## {name}: true order {n_true}; {info}")
        print(f"MDL/BIC picks order {n_mdl}; V/E[V] at the true order {dict((r[0], r[2]) for r in rows)[n_true]:.3g}")
        print("| order | V | V / E[V] | MDL |\n|---:|---:|---:|---:|")
        for n, V, ratio, mdl in rows:
            print(f"| {n} | {V:.6g} | {ratio:.4g} | {mdl:.6g} |")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
