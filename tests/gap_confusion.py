"""Run the gap workflow on hidden-effect cases and tabulate what it names (used by the tests
and by ``python -m tests.gap_confusion`` / ``bench``-style runs for the full confusion matrix)."""

from __future__ import annotations

import time

import gap_cases as C
import numpy as np

from workbench.gap import find_gap

F_GAP = np.arange(2.0, 3000.0, 2.0)


def kind_for(effects: tuple[str, ...], seed: int) -> str:
    """Condition of a case: friction and ripple need detection lines (``"a"``); else alternate."""
    if any(e in ("friction", "force_ripple") for e in effects):
        return "a"
    return "a" if seed % 2 == 0 else "b"


def run_case(effects: tuple[str, ...], seed: int) -> dict:
    kind = kind_for(effects, seed)
    ds, hidden = C.case(effects, seed, kind)
    t0 = time.perf_counter()
    res = find_gap(ds)
    seconds = time.perf_counter() - t0
    out = {"hidden": effects, "seed": seed, "kind": kind, "named": res.effects, "first": res.effect,
           "seconds": seconds, "params": [f.effect.to_text() for f in res.findings],
           "truth": [h.to_text() for h in hidden]}
    if effects and all(e in C.LINEAR for e in effects):
        Gt = C.true_response(hidden, F_GAP, ds.fs)
        g0 = C.frf_gap(res.response(F_GAP, augmented=False), Gt, F_GAP)
        g1 = C.frf_gap(res.response(F_GAP), Gt, F_GAP)
        out.update(gap_before=g0, gap_after=g1, shrink=1.0 - g1 / g0)
    return out


def correct(row: dict) -> bool:
    """Single effect (or none): the first named is the hidden one; two: both named."""
    hidden = tuple(row["hidden"])
    if not hidden:
        return row["first"] == "none"
    if len(hidden) == 1:
        return row["first"] == hidden[0]
    return set(hidden) <= set(row["named"])


def table(rows: list[dict]) -> str:
    """Confusion matrix (hidden -> first named) as a Markdown table."""
    names = sorted({r["first"] for r in rows} | {(r["hidden"][0] if len(r["hidden"]) == 1 else "")
                                                for r in rows} - {""})
    singles = [r for r in rows if len(r["hidden"]) <= 1]
    hidden = sorted({(r["hidden"][0] if r["hidden"] else "none") for r in singles})
    lines = ["| hidden \\ named | " + " | ".join(names) + " | cases | shrink (median) |",
             "|---|" + "---|" * (len(names) + 2)]
    for h in hidden:
        rs = [r for r in singles if (r["hidden"][0] if r["hidden"] else "none") == h]
        counts = [sum(r["first"] == n for r in rs) for n in names]
        sh = [r["shrink"] for r in rs if "shrink" in r]
        lines.append(f"| {h} | " + " | ".join(str(c) if c else "." for c in counts) +
                     f" | {len(rs)} | {np.median(sh):.3f} |" if sh else
                     f"| {h} | " + " | ".join(str(c) if c else "." for c in counts) + f" | {len(rs)} | - |")
    return "\n".join(lines)


if __name__ == "__main__":
    import json
    import sys

    seeds = range(int(sys.argv[1]) if len(sys.argv) > 1 else 4)
    cases = [((), s) for s in range(2 * len(seeds))]
    cases += [((e,), s) for e in C.LINEAR + C.NONLINEAR for s in seeds]
    pairs = [("time_delay", "mode_shift"), ("gain_error", "extra_mode"), ("sensor_crosstalk", "actuator_lag"),
             ("quantization", "time_delay"), ("parasitic_stiffness", "mode_shift"), ("gain_error", "time_delay")]
    cases += [(p, s) for p in pairs for s in range(2)]
    rows = []
    for effects, s in cases:
        r = run_case(effects, 100 + s)
        rows.append(r)
        print(json.dumps(r, default=float), flush=True)
    print(table(rows))
    ok = [correct(r) for r in rows if len(r["hidden"]) == 1]
    none = [correct(r) for r in rows if not r["hidden"]]
    two = [correct(r) for r in rows if len(r["hidden"]) == 2]
    sh = [r["shrink"] for r in rows if "shrink" in r and len(r["hidden"]) == 1]
    print(f"single: {np.mean(ok):.3f} of {len(ok)}; none false alarms {1 - np.mean(none):.3f} of {len(none)}; "
          f"two: {np.mean(two):.3f} of {len(two)}; median shrink {np.median(sh):.3f}; "
          f"max seconds {max(r['seconds'] for r in rows):.1f}")
