"""The automatic order on short records: 50 SISO and 50 2 x 2 draws (``tests/order_cases.py``).

Each record (400-1000 samples) is identified on its first half with the default settings
(``identify_ort``, open loop, automatic order) and with the true order, and both models are
simulated on the second half (``simulation_vaf``, initial state by least squares). Reported
per draw and in total: the chosen against the true order, the held-out VAF of both, and
whether the estimate is stable. Run::

    PYTHONPATH=. python tests/eval_order_selection.py [--draws 50] [--seed0 0] [--out table.md]

The fast subset with fresh seeds is ``tests/test_identify_order.py``.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))

import order_cases  # noqa: E402

from workbench.data import Dataset  # noqa: E402
from workbench.identify import identify_ort, simulation_vaf  # noqa: E402

#: Seeds of the evaluation: ``EVAL_SEED0 + k`` for draw ``k`` (the fast test uses others).
EVAL_SEED0 = 0


def evaluate(seed: int, n_io: int) -> dict:
    """One draw: the automatic and the true order, identified on the first half, scored on the second."""
    rec = order_cases.draw(seed, n_in=n_io, n_out=n_io)
    h = rec.u.shape[0] // 2
    data = Dataset(fs=1.0, r=rec.u[:h], u=rec.u[:h], y=rec.y[:h], r_entry="input")
    t0 = time.perf_counter()
    auto = identify_ort(data)
    seconds = time.perf_counter() - t0
    true = identify_ort(data, rec.order)
    vaf = float(np.mean(simulation_vaf(auto.model, rec.u[None, h:], rec.y[None, h:])))
    vaf_true = float(np.mean(simulation_vaf(true.model, rec.u[None, h:], rec.y[None, h:])))
    return {"seed": seed, "io": f"{n_io}x{n_io}", "samples": rec.u.shape[0], "noise": rec.noise,
            "true": rec.order, "chosen": auto.order, "vaf": vaf, "vaf_true": vaf_true,
            "stable": bool(np.max(np.abs(auto.model.poles())) < 1.0), "seconds": seconds}


def table(rows: list[dict]) -> str:
    """The per-draw table and the summary, in Markdown."""
    out = ["| seed | io | samples | noise [% rms] | true order | chosen | held-out VAF [%] | true order's [%] "
           "| stable |", "|---:|---|---:|---:|---:|---:|---:|---:|---|"]
    for r in rows:
        out.append(f"| {r['seed']} | {r['io']} | {r['samples']} | {100 * r['noise']:.1f} | {r['true']} | {r['chosen']} "
                   f"| {r['vaf']:.2f} | {r['vaf_true']:.2f} | {'yes' if r['stable'] else 'NO'} |")
    out.append("")
    out.append("| io | draws | order within 2 | VAF within 1 point | VAF gap median / max [points] | stable "
               "| seconds per draw |")
    out.append("|---|---:|---:|---:|---:|---:|---:|")
    for io in sorted({r["io"] for r in rows}):
        sel = [r for r in rows if r["io"] == io]
        within = sum(abs(r["chosen"] - r["true"]) <= 2 for r in sel)
        gap = np.array([r["vaf_true"] - r["vaf"] for r in sel])
        close = int(np.sum(gap <= 1.0))
        stable = sum(r["stable"] for r in sel)
        sec = np.mean([r["seconds"] for r in sel])
        out.append(f"| {io} | {len(sel)} | {within} ({100 * within / len(sel):.0f} %) | {close} "
                   f"({100 * close / len(sel):.0f} %) | {np.median(gap):.3f} / {gap.max():.3f} | {stable} "
                   f"| {sec:.2f} |")
    return "\n".join(out) + "\n"


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--draws", type=int, default=50)
    ap.add_argument("--seed0", type=int, default=EVAL_SEED0)
    ap.add_argument("--out", default=None, help="also write the Markdown table to this file")
    args = ap.parse_args(argv)
    rows = []
    for n_io in (1, 2):
        for k in range(args.draws):
            rows.append(evaluate(args.seed0 + k + 100_000 * n_io, n_io))
            print(rows[-1], file=sys.stderr, flush=True)
    text = table(rows)
    print(text)
    if args.out:
        Path(args.out).write_text(text)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
