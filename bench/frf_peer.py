"""A peer for the fit on a measured FRF: sdypy-EMA's LSCF (polymax) poles beside the workbench's fit.

``python -m bench.frf_peer FRF.npz FITTED.npz [--band 700,1296]``: the FRF file (any format
:func:`workbench.frf_files.load_frf` reads, e.g. the LPM FRF of ``workbench frf``) and the
fitted model of ``workbench fit FRF.npz``. sdypy-EMA (the ``bench`` extra) takes every element
of the FRF as one location (a common-denominator model: the poles are shared), runs LSCF up to
order ``--order`` in the band, picks the stable poles closest to the fitted frequencies
(``select_closest_poles``) and reconstructs the FRF by LSFD. The FRF's lines must lie on a
uniform grid ``k df`` with every line of the band present (an LPM FRF's do): sdypy-EMA takes
its frequencies from 0 Hz. Printed and written as JSON: per
flexible mode the frequency and damping of both, their differences from the truth when
``--truth`` names a model file, and each one's relative FRF residual in the band
(``||G_model - G||_F / ||G||_F`` over the band's lines).
"""

from __future__ import annotations

import argparse
import json
import time

import numpy as np

from workbench.fit.files import load_model
from workbench.frf_files import load_frf


def _residual(H: np.ndarray, G: np.ndarray) -> float:
    return float(np.linalg.norm(H - G) / np.linalg.norm(G))


def run(frf_path: str, fitted_path: str, band: tuple[float, float], order: int = 60, truth: str | None = None) -> dict:
    import sdypy.EMA as ema

    frf = load_frf(frf_path)
    model = load_model(fitted_path)
    # sdypy-EMA takes a uniform grid from 0 Hz: the FRF's lines on k df, zeros where it has none
    # below the band (not used: the band's lines must all be there)
    df = float(np.median(np.diff(frf.f_hz)))
    k = np.rint(frf.f_hz / df).astype(int)
    if not np.allclose(k * df, frf.f_hz, rtol=1e-9):
        raise SystemExit("frf: expected lines on a uniform grid k df (as an LPM FRF's)")
    l, m = frf.G.shape[1:]
    upto = frf.f_hz <= band[1] + 2.5 * df              # two lines beyond the band (EMA's upper end is open)
    grid = df * np.arange(int(k[upto].max()) + 1)
    full = np.zeros((l * m, grid.size), complex)
    full[:, k[upto]] = frf.G[upto].reshape(-1, l * m).T
    keep = (grid >= band[0]) & (grid <= band[1])
    if np.any(np.all(full[:, keep] == 0, axis=0)):
        raise SystemExit(f"frf: expected every line of the grid in the band {band} Hz")
    f = grid[keep]
    flat = full[:, keep]                                # (locations, n) in the band
    fl = model.indices("flexible")
    fit_f, fit_z = model.frequency_hz[fl], model.zeta[fl]
    inside = (fit_f >= band[0]) & (fit_f <= band[1])
    t0 = time.perf_counter()
    peer = ema.Model(frf=full, freq=grid, lower=band[0], upper=band[1] + df, pol_order_high=order,
                     frf_form="receptance")
    peer.get_poles(method="lscf", show_progress=False)
    peer.select_closest_poles(list(fit_f[inside]), f_window=20)
    H, _ = peer.get_constants(method="lsfd", whose_poles="own", FRF_ind="all")
    t_peer = time.perf_counter() - t0
    H = np.asarray(H)                                   # EMA reconstructs on its grid up to `upper`
    if np.any(keep[H.shape[1]:]):
        raise SystemExit(f"sdypy-EMA reconstructed {H.shape[1]} lines, fewer than the band needs")
    H = H[:, keep[:H.shape[1]]]
    G_fit = model.to_statespace().c2d(1.0 / frf.fs).frequency_response(f).reshape(f.size, l * m).T
    rows = []
    true_f = true_z = None
    if truth:
        tm = load_model(truth)
        true_f, true_z = tm.frequency_hz[tm.indices("flexible")], tm.zeta[tm.indices("flexible")]
    for i, (ff, zz) in enumerate(zip(fit_f[inside], fit_z[inside])):
        row = {"mode": str(np.asarray(model.mode_names)[fl][inside][i]), "workbench_hz": float(ff),
               "workbench_zeta": float(zz), "peer_hz": float(peer.nat_freq[i]), "peer_zeta": float(peer.nat_xi[i])}
        if true_f is not None:
            j = int(np.argmin(np.abs(true_f - ff)))
            row.update(true_hz=float(true_f[j]), true_zeta=float(true_z[j]))
        rows.append(row)
    return {"frf": frf_path, "method": frf.method, "band_hz": list(band), "lines": int(f.size), "elements": l * m,
            "lscf_order": order, "modes": rows, "residual_workbench": _residual(G_fit, flat),
            "residual_peer": _residual(H, flat), "peer_seconds": t_peer}


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m bench.frf_peer", description=__doc__.split("\n\n")[0])
    ap.add_argument("frf")
    ap.add_argument("fitted")
    ap.add_argument("--band", default="700,1296")
    ap.add_argument("--order", type=int, default=60)
    ap.add_argument("--truth", default=None, help="model file of the true plant (for the errors)")
    ap.add_argument("--json", default=None, help="write the result here")
    args = ap.parse_args(argv)
    lo, hi = (float(v) for v in args.band.split(","))
    res = run(args.frf, args.fitted, (lo, hi), args.order, args.truth)
    text = json.dumps(res, indent=2)
    if args.json:
        from workbench.io import atomic_write_text

        atomic_write_text(args.json, text)
    print(text)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
