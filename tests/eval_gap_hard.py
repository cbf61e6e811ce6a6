"""The gap workflow on the hard set: data from independent physics (:mod:`gap_physics`).

Realistic noise and the 20 Hz force disturbance in every case, half the seeds at 12 kHz full
multisine, milder effects than the library tests', effects outside the library, pairs and
none cases, fresh seeds (``--seed0``). Every rate is printed with its sample size and a 95 %
Wilson interval; rows are appended to ``--out`` (JSON lines) as they finish, so a run can be
stopped and summarised (``--summary FILE``).

    python tests/eval_gap_hard.py --none 100 --seeds 4 --out hard.jsonl
    python tests/eval_gap_hard.py --groups pair --pair-seeds 2 --seed0 2000 --out pairs.jsonl
    python tests/eval_gap_hard.py --summary hard.jsonl

Scoring: a library single is right when it is named first; a pair when both are named and
nothing else; a none case when ``none`` comes out and the check passes (``explained``); an
outside effect is *honest* unless it is reported as explained while the FRF gap to the true
plant stays above 20 % of its start (nonlinear ones: unless reported explained).
The search runs on the record's noise model (``GapSettings(noise="record")``).
"""

from __future__ import annotations

import argparse
import json
import time

import gap_physics as P
import numpy as np

from workbench.gap import GapSettings, find_gap

F_GAP = np.arange(2.0, 3000.0, 2.0)
PAIRS = (("sensor_crosstalk", "actuator_lag"), ("time_delay", "mode_shift"), ("gain_error", "extra_mode"),
         ("gain_error", "parasitic_stiffness"), ("sensor_crosstalk", "mode_shift"), ("time_delay", "gain_error"))


def kind_for(seed: int) -> str:
    return "a" if seed % 2 == 0 else "b"


def run(effects: tuple[str, ...], seed: int) -> dict:
    kind = kind_for(seed)
    ds, ph = P.case(effects, seed, kind)
    t0, c0 = time.perf_counter(), time.process_time()
    res = find_gap(ds, settings=GapSettings(noise="record"))
    row = {"hidden": list(effects), "seed": seed, "kind": kind, "named": list(res.effects), "first": res.effect,
           "explained": res.explained, "seconds": time.perf_counter() - t0, "cpu_seconds": time.process_time() - c0,
           "truth": {k: v for k, v in ph.notes.items()}, "found": [f.effect.to_text() for f in res.findings],
           "lr": [float(f.lr) for f in res.findings], "p_values": [float(f.p_value) for f in res.findings],
           "notes": list(res.notes),
           "detection_distorted": None if res.nonlinear is None else bool(res.nonlinear.distorted),
           "band_distorted": None if res.nonlinear is None else bool(res.nonlinear.band_distorted),
           "windows": None if res.check is None else len(res.check.windows),
           "flags": None if res.check is None else [f["reason"] for f in res.check.flags]}
    if ph.linear and effects:
        Gt = P.true_response(ph, F_GAP, ds.fs)

        def rel(G):
            e = np.linalg.norm(G - Gt, axis=(1, 2)) / np.linalg.norm(Gt, axis=(1, 2))
            return float(np.sqrt(np.mean(e**2)))

        g0, g1 = rel(res.response(F_GAP, augmented=False)), rel(res.response(F_GAP))
        row.update(gap_before=g0, gap_after=g1, shrink=1.0 - g1 / g0)
    return row


def group(row: dict) -> str:
    h = row["hidden"]
    if not h:
        return "none"
    if len(h) == 2:
        return "pair"
    return "library" if h[0] in P.LIBRARY else "outside"


def correct(row: dict) -> bool:
    g, h = group(row), row["hidden"]
    if g == "none":
        return row["first"] == "none" and bool(row["explained"])
    if g == "library":
        return row["first"] == h[0]
    if g == "pair":
        return sorted(row["named"]) == sorted(h)
    # outside: honest unless reported explained while the gap stays above 20 % of its start
    if row["explained"]:
        return "shrink" in row and row["shrink"] >= 0.8
    return True


def wilson(k: int, n: int, z: float = 1.96) -> tuple[float, float]:
    """95 % Wilson interval of a rate ``k / n``."""
    if n == 0:
        return float("nan"), float("nan")
    p = k / n
    d = 1 + z * z / n
    c = (p + z * z / (2 * n)) / d
    h = z * np.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / d
    return max(0.0, c - h), min(1.0, c + h)


def summary(rows: list[dict]) -> str:
    out = []
    for g in ("library", "pair", "none", "outside"):
        rs = [r for r in rows if group(r) == g]
        if not rs:
            continue
        k = sum(correct(r) for r in rs)
        lo, hi = wilson(k, len(rs))
        out.append(f"{g}: {k} of {len(rs)} right ({k / max(len(rs), 1):.1%}, 95 % CI {lo:.1%}-{hi:.1%})")
    none = [r for r in rows if group(r) == "none"]
    fa = sum(not correct(r) for r in none)
    lo, hi = wilson(fa, len(none))
    out.append(f"false alarms on none: {fa} of {len(none)} (95 % CI {lo:.1%}-{hi:.1%})")
    for g in ("library", "pair"):
        sh = [r["shrink"] for r in rows if group(r) == g and "shrink" in r]
        if sh:
            out.append(f"median shrink over {g} cases: {np.median(sh):.3f}, min {min(sh):.3f} (n = {len(sh)})")
    out.append(f"seconds a case: median {np.median([r['seconds'] for r in rows]):.1f}, max "
               f"{max(r['seconds'] for r in rows):.1f}; cpu seconds median "
               f"{np.median([r['cpu_seconds'] for r in rows]):.1f}, max {max(r['cpu_seconds'] for r in rows):.1f}")
    # confusion: hidden -> first named
    singles = [r for r in rows if len(r["hidden"]) <= 1]
    hidden = sorted({r["hidden"][0] if r["hidden"] else "none" for r in singles})
    named = sorted({r["first"] for r in singles})
    out.append("")
    out.append("| hidden \\ named | " + " | ".join(named) + " | explained | cases |")
    out.append("|---|" + "---|" * (len(named) + 2))
    for h in hidden:
        rs = [r for r in singles if (r["hidden"][0] if r["hidden"] else "none") == h]
        cells = [str(sum(r["first"] == n for r in rs)) or "." for n in named]
        cells = [c if c != "0" else "." for c in cells]
        out.append(f"| {h} | " + " | ".join(cells) + f" | {sum(bool(r['explained']) for r in rs)} | {len(rs)} |")
    pairs = [r for r in rows if len(r["hidden"]) == 2]
    if pairs:
        out.append("")
        out.append("| pair | named | explained | shrink | seed (condition) |")
        out.append("|---|---|---|---|---|")
        for r in pairs:
            out.append(f"| {' + '.join(r['hidden'])} | {', '.join(r['named']) or 'none'} | {r['explained']} |"
                       f" {r.get('shrink', float('nan')):.3f} | {r['seed']} ({r['kind']}) |")
    return "\n".join(out)


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--none", type=int, default=100)
    ap.add_argument("--seeds", type=int, default=4)
    ap.add_argument("--seed0", type=int, default=1000)
    ap.add_argument("--out", default="gap_hard.jsonl")
    ap.add_argument("--summary")
    ap.add_argument("--only", choices=("none", "effects"))
    ap.add_argument("--groups", default="library,outside,pair,none",
                    help="comma-separated groups to run (library, outside, pair, none)")
    ap.add_argument("--pair-seeds", type=int, default=None, help="seeds per pair (default: half of --seeds)")
    a = ap.parse_args()
    if a.summary:
        rows = [json.loads(s) for s in open(a.summary)]
        print(summary(rows))
        return
    groups = {g.strip() for g in a.groups.split(",")}
    if a.only == "none":
        groups &= {"none"}
    elif a.only == "effects":
        groups -= {"none"}
    cases = []
    singles = (P.LIBRARY if "library" in groups else ()) + (P.OUTSIDE if "outside" in groups else ())
    cases += [((e,), a.seed0 + s) for s in range(a.seeds) for e in singles]
    if "pair" in groups:
        n_pair = a.pair_seeds if a.pair_seeds is not None else max(1, a.seeds // 2)
        cases += [(p, a.seed0 + s) for s in range(n_pair) for p in PAIRS]
    if "none" in groups:
        cases += [((), a.seed0 + 500 + s) for s in range(a.none)]
    with open(a.out, "a") as fh:
        for effects, seed in cases:
            try:
                row = run(effects, seed)
            except Exception as exc:  # noqa: BLE001 - a failing case is a result too
                row = {"hidden": list(effects), "seed": seed, "kind": kind_for(seed), "named": [], "first": "error",
                       "explained": None, "seconds": float("nan"), "cpu_seconds": float("nan"),
                       "error": f"{type(exc).__name__}: {exc}"}
            fh.write(json.dumps(row, default=float) + "\n")
            fh.flush()
            print(json.dumps({k: row[k] for k in ("hidden", "seed", "named", "explained", "seconds")}), flush=True)


if __name__ == "__main__":
    main()
