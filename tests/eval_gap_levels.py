"""Two excitation levels on the stage's independent physics (:mod:`gap_physics`): is the level effect named?

Every case simulates the same closed-loop experiment (condition ``a`` or ``b`` by seed, realistic
noise and the 20 Hz disturbance) at two levels of the excitation (``--low``, ``--high``) with one
amplitude-dependent effect in the physics (a cubic spring on a rigid axis, an amplifier's
saturation or dead zone on one input) or none, and runs :func:`workbench.gap.compare_levels`
against the nominal model. Right: ``cubic_spring`` -> ``nonlinear_stiffness`` (hardening, on the
right axis), ``saturation`` -> ``saturation`` and ``dead_zone`` -> ``dead_zone`` (on the right
input), ``none`` -> ``none``. Rates with their sample size and a 95 % Wilson interval.

    python tests/eval_gap_levels.py --seeds 3 --out levels.jsonl
    python tests/eval_gap_levels.py --summary levels.jsonl
"""

from __future__ import annotations

import argparse
import json
import time

import gap_physics as P
import numpy as np
from eval_gap_hard import kind_for, wilson

from workbench.gap import compare_levels
from workbench.models import paper_model

EFFECTS = ("cubic_spring", "saturation", "dead_zone", "none")
EXPECT = {"cubic_spring": "nonlinear_stiffness", "saturation": "saturation", "dead_zone": "dead_zone", "none": "none"}


def run(effect: str, seed: int, low: float, high: float) -> dict:
    kind = kind_for(seed)
    ph = P.physics(() if effect == "none" else (effect,), seed, kind)
    ds_l = P.simulate(ph, kind, seed, level=low)
    ds_h = P.simulate(ph, kind, seed, level=high)
    t0, c0 = time.perf_counter(), time.process_time()
    res = compare_levels(ds_l, ds_h)
    names = paper_model()
    target = None
    if effect == "cubic_spring":
        target = names.mode_names[ph.notes[f"{effect}.axis"]]
    elif effect in ("saturation", "dead_zone"):
        target = names.input_names[ph.notes[f"{effect}.input"]]
    p = res.parameters
    got = p.get("mode", p.get("input"))
    ok = res.effect == EXPECT[effect] and (target is None or got == target)
    return {"hidden": effect, "seed": seed, "kind": kind, "named": res.effect, "target": target, "found": got,
            "right": bool(ok), "parameters": p, "truth": ph.notes, "seconds": time.perf_counter() - t0,
            "cpu_seconds": time.process_time() - c0, "best": res.candidates[:3]}


def summary(rows: list[dict]) -> str:
    out = []
    for e in EFFECTS:
        rs = [r for r in rows if r["hidden"] == e]
        if not rs:
            continue
        k = sum(r["right"] for r in rs)
        lo, hi = wilson(k, len(rs))
        named = {}
        for r in rs:
            named[r["named"]] = named.get(r["named"], 0) + 1
        out.append(f"{e}: {k} of {len(rs)} right ({k / len(rs):.0%}, 95 % CI {lo:.0%}-{hi:.0%}); named {named}")
    k = sum(r["right"] for r in rows)
    lo, hi = wilson(k, len(rows))
    out.append(f"all: {k} of {len(rows)} ({lo:.0%}-{hi:.0%}); cpu seconds of the comparison: median "
               f"{np.median([r['cpu_seconds'] for r in rows]):.1f}, max {max(r['cpu_seconds'] for r in rows):.1f}")
    return "\n".join(out)


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--seeds", type=int, default=3)
    ap.add_argument("--seed0", type=int, default=3000)
    ap.add_argument("--low", type=float, default=0.5)
    ap.add_argument("--high", type=float, default=1.0)
    ap.add_argument("--effects", default=",".join(EFFECTS))
    ap.add_argument("--out", default="gap_levels.jsonl")
    ap.add_argument("--summary")
    a = ap.parse_args()
    if a.summary:
        print(summary([json.loads(s) for s in open(a.summary)]))
        return
    with open(a.out, "a") as fh:
        for s in range(a.seeds):
            for e in a.effects.split(","):
                row = run(e, a.seed0 + s, a.low, a.high)
                fh.write(json.dumps(row, default=float) + "\n")
                fh.flush()
                print(json.dumps({k: row[k] for k in ("hidden", "seed", "named", "found", "target", "right",
                                                      "cpu_seconds")}), flush=True)


if __name__ == "__main__":
    main()
