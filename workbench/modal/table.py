"""The modal table (Table 1 and eqs. (24)-(25) of the paper) as text, as columns and as JSON.

The report section built from them is :func:`workbench.sections.add_modal_section`.
"""

from __future__ import annotations

import numpy as np

from ..errors import ModalError
from ..models import ModalModel
from .conversion import ModalConversion
from .criteria import Criteria, modal_criteria

__all__ = ["modal_table", "modal_dict", "mode_columns", "verdict_notes", "band_note"]


#: The mode table's quantities with their units (``b_i`` maps the inputs to the modal
#: acceleration, ``q'' = b u``, in output units per input unit and s^2; a mode's Hankel measure
#: is a gain, its band H2 norm ``sqrt(int |G_i|^2 dw / pi)`` a gain times sqrt(rad/s)).
UNITS = {
    "damping ratio": "damping ratio [1]",
    "norm b": "norm b [output units / (input units s^2)]",
    "Hankel gamma": "Hankel gamma [output units / input units]",
    "band H2": "band H2 [output units / (input units sqrt(s))]",
    "complexity": "complexity [1]",
}


def _g(x: float) -> str:
    return "-" if x is None or not np.isfinite(x) else f"{x:.4g}"


def _yn(x) -> str:
    return "yes" if bool(x) else "no"


def band_note(modal: ModalModel, criteria: Criteria) -> str:
    """What the band of the H2 norms is and why (one sentence for the table and the JSON)."""
    lo, hi = criteria.band_hz
    nonrigid = modal.frequency_hz[[i for i in range(modal.n_modes) if modal.kinds[i] != "rigid"]]
    text = f"Band of the H2 norms: {lo:.4g}-{hi:.4g} Hz"
    if nonrigid.size and np.isclose(hi, nonrigid.min(), rtol=1e-12):
        text += (f", from {lo:.4g} Hz up to the lowest non-rigid mode ({hi:.4g} Hz): the band below the "
                 "resonances, where the rigid modes act; each mode's 'band H2' is its response's H2 norm over it")
        if not modal.indices("rigid").size:
            text += " (without rigid modes it ranks the modes' quasi-static contributions)"
    else:
        text += ": each mode's 'band H2' is its response's H2 norm over it"
    text += ("; by default it starts at the lowest excited line the model file records, else at 1 Hz, or a "
             "decade below the lowest non-rigid mode when that is lower")
    return text + " (set it with modal_criteria(band_hz=...) or workbench modal --band-hz LO HI)."


def verdict_notes(modal: ModalModel, criteria: Criteria) -> list[str]:
    """Why the paper's criteria and the exact PBH test disagree, when they do (else empty)."""
    out = []
    paper_c, pbh_c = criteria.paper_verdict["controllable"], criteria.controllable
    n_flex = sum(k != "rigid" for k in modal.kinds)
    if pbh_c and not paper_c:
        text = ("The paper's controllability verdict differs from PBH because Lemma 1 assumes the flexible "
                "input rows b_i linearly independent (read pairwise: no two parallel); that is the lemma's "
                "assumption, not a condition of controllability. PBH (exact) needs independence only among "
                "modes that share an eigenvalue, so modes with distinct frequencies are controllable even "
                "with parallel rows")
        if modal.n_inputs < n_flex:
            text += (f"; with {modal.n_inputs} input{'s' if modal.n_inputs != 1 else ''} and {n_flex} flexible "
                     f"modes the rows cannot be independent (with one input every row is a multiple of every "
                     f"other)")
        out.append(text + ".")
    if criteria.paper_verdict["observable"] and not criteria.observable:
        out.append("The paper's observability verdict differs from PBH because Lemma 2 asks only for nonzero "
                   "output columns; PBH (exact) also finds a rigid mode seen in velocity only, or a block with a "
                   "cancelled pole, unobservable.")
    return out


def modal_table(modal: ModalModel, criteria: Criteria | None = None,
                complexity: np.ndarray | None = None) -> str:
    """Markdown: a mode table (like Table 1), the input rows ``b_i`` (eq. (24)) and the output
    columns ``c_qi``, ``c_vi`` (eqs. (20), (25)).

    Examples
    --------
    >>> from workbench import paper_model
    >>> print(modal_table(paper_model()).splitlines()[2][:40])
    | x | rigid | 0 | - | 7.6e+05 | - | 1.57
    """
    if not isinstance(modal, ModalModel):
        raise ModalError(f"modal: expected a ModalModel, got {type(modal).__name__}")
    crit = criteria if criteria is not None else modal_criteria(modal)
    comp = np.zeros(modal.n_modes) if complexity is None else np.asarray(complexity, float)
    lines = [
        "| mode | kind | frequency [Hz] | " + " | ".join(UNITS[k] for k in UNITS)
        + " | controllable (paper / PBH) | observable (paper / PBH) |",
        "|---|---|---|---|---|---|---|---|---|---|",
    ]
    nb = np.linalg.norm(modal.b, axis=1)
    for i, name in enumerate(modal.mode_names):
        rigid = modal.kinds[i] == "rigid"
        lines.append(
            f"| {name} | {modal.kinds[i]} | {0 if rigid else _g(modal.frequency_hz[i])} | "
            f"{'-' if rigid else _g(modal.zeta[i])} | {nb[i]:.3g} | {_g(crit.hankel[i])} | "
            f"{crit.h2_band[i]:.4g} | {comp[i]:.2g} | "
            f"{_yn(crit.paper_controllable[i])} / {_yn(crit.pbh_controllable[i])} | "
            f"{_yn(crit.paper_observable[i])} / {_yn(crit.pbh_observable[i])} |"
        )
    lines += ["", f"Paper criteria (Lemmas 1, 2): controllable {_yn(crit.paper_verdict['controllable'])}, "
              f"observable {_yn(crit.paper_verdict['observable'])}. PBH (exact rank test): controllable "
              f"{_yn(crit.controllable)}, observable {_yn(crit.observable)}."]
    lines += [*verdict_notes(modal, crit), "", band_note(modal, crit), ""]
    lines += ["Modal input rows b_i (eq. (24)):", "",
              "| mode | " + " | ".join(modal.input_names) + " |",
              "|---|" + "---|" * modal.n_inputs]
    for i, name in enumerate(modal.mode_names):
        lines.append(f"| {name} | " + " | ".join(f"{v:.4g}" for v in modal.b[i]) + " |")
    heads = [f"c_q {n} | c_v {n}" for n in modal.mode_names]
    lines += ["", "Modal output columns c_qi, c_vi (eqs. (20), (25)):", "",
              "| output | " + " | ".join(heads) + " |", "|---|" + "---|---|" * modal.n_modes]
    for r, out in enumerate(modal.output_names):
        cells = [f"{modal.c_q[r, i]:.4g} | {modal.c_v[r, i]:.4g}" for i in range(modal.n_modes)]
        lines.append(f"| {out} | " + " | ".join(cells) + " |")
    if crit.notes:
        lines += [""] + [f"- {n}" for n in crit.notes]
    return "\n".join(lines) + "\n"


def modal_dict(modal: ModalModel, criteria: Criteria | None = None,
               conversion: ModalConversion | None = None) -> dict:
    """The JSON form: ``modes`` (kind, frequency, damping, vectors, complexity, Hankel measure,
    verdicts), ``paper_criteria`` and ``pbh`` for the whole model, ``conversion_error``."""
    crit = criteria if criteria is not None else modal_criteria(modal)
    comp = conversion.complexity if conversion is not None else np.zeros(modal.n_modes)
    modes = []
    for i, name in enumerate(modal.mode_names):
        rigid = modal.kinds[i] == "rigid"
        h = crit.h2_band[i] if rigid else crit.hankel[i]
        if not rigid and not np.isfinite(h):
            h = crit.hankel_block[i]
        modes.append({
            "name": name, "kind": modal.kinds[i],
            "frequency_hz": float(modal.frequency_hz[i]), "damping_ratio": float(modal.zeta[i]),
            "b": modal.b[i].tolist(), "c_q": modal.c_q[:, i].tolist(), "c_v": modal.c_v[:, i].tolist(),
            "complexity": float(comp[i]),
            "hankel": None if not np.isfinite(h) else float(h),
            "hankel_measure": "band_h2" if rigid else "hankel_gamma",
            "controllable": bool(crit.pbh_controllable[i]), "observable": bool(crit.pbh_observable[i]),
            "paper_controllable": bool(crit.paper_controllable[i]),
            "paper_observable": bool(crit.paper_observable[i]),
        })
    out = {
        "modes": modes,
        "paper_criteria": crit.paper_verdict,
        "pbh": crit.pbh_verdict,
        "conversion_error": None if conversion is None else float(conversion.conversion_error),
        "band_hz": list(crit.band_hz),
        "input_names": list(modal.input_names), "output_names": list(modal.output_names),
        "notes": list(crit.notes), "verdict_notes": verdict_notes(modal, crit), "band_note": band_note(modal, crit),
    }
    if conversion is not None:
        out["conversion"] = conversion.to_dict()
    return out


def mode_columns(modal: ModalModel, criteria: Criteria, complexity=None) -> dict:
    """The mode table (Table 1 plus verdicts) as columns: ``{header: values}``."""
    comp = np.zeros(modal.n_modes) if complexity is None else np.asarray(complexity, float)
    rigid = [k == "rigid" for k in modal.kinds]
    return {
        "mode": list(modal.mode_names), "kind": list(modal.kinds),
        "frequency [Hz]": ["0" if r else _g(f) for r, f in zip(rigid, modal.frequency_hz)],
        UNITS["damping ratio"]: ["-" if r else _g(z) for r, z in zip(rigid, modal.zeta)],
        UNITS["norm b"]: [f"{v:.3g}" for v in np.linalg.norm(modal.b, axis=1)],
        UNITS["Hankel gamma"]: [_g(h) for h in criteria.hankel],
        UNITS["band H2"]: [f"{h:.4g}" for h in criteria.h2_band],
        UNITS["complexity"]: [f"{c:.2g}" for c in comp],
        "controllable (paper / PBH)": [f"{_yn(a)} / {_yn(b)}" for a, b in
                                       zip(criteria.paper_controllable, criteria.pbh_controllable)],
        "observable (paper / PBH)": [f"{_yn(a)} / {_yn(b)}" for a, b in
                                     zip(criteria.paper_observable, criteria.pbh_observable)],
    }
