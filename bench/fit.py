"""The structured-fit benchmark: ORT, its modal conversion and the two CasADi fits against the truth.

On every periodic closed-loop dataset (``default``, ``noisy``; the fit needs the
nonparametric FRF, so non-periodic data such as ``white`` and the open-loop robot arm are
outside its scope) the workbench's chain runs in this process, each step timed:

1. ``estimate_frf`` (the nonparametric FRF the refinement fits);
2. ``identify_ort`` at the true order (as in :mod:`bench.identification`) -- row *ORT*;
3. ``to_modal(est.model, rigid_tol_hz=est.rigid_tol_hz)`` -- row *modal conversion*;
4. ``starting_model`` then ``fit_modal``: the fit to the estimate (``history[0]``) -- row
   *fit to the estimate* -- and its refinement on the FRF (``model``) -- row *refined fit*.

Every model is scored with :func:`bench.identification.score_closed_loop` (its zero-order-hold
discretization at the data's rate against that of the true stage): flexible-mode frequency and
damping errors and the relative FRF error in 1-20 Hz and 20 Hz-3 kHz, the same metric as the
identification benchmark. Structured (modal) models also get the rigid b-row error: the worst
row of ``||H_i - H0_i|| / ||H0_i||`` with ``H = c_q[:, rigid] b[rigid]`` the rigid-body
compliance (``= b[rigid]`` for the unit output columns of eq. (20), so these are the b rows of
eq. (24) for the truth and for the fits). For the refined fit the reported standard deviations
of the flexible frequencies and dampings stand beside the actual errors.

The peers' rows are read from the identification benchmark's results for the same datasets
(``bench/results/identification.json``); they are not rerun.
"""

from __future__ import annotations

import datetime as _dt
import platform
import time
import warnings
from collections.abc import Callable, Iterable
from dataclasses import dataclass

import numpy as np

from .datasets import BenchDataset, simulated_datasets
from .identification import BANDS, score_closed_loop, to_json

__all__ = ["FitBenchConfig", "FIT_SCHEMA", "STEPS", "workbench_dataset", "run_chain", "rigid_b_error",
           "score_modal", "score_chain", "peer_rows", "fit_benchmark", "render_fit_markdown", "to_json"]

FIT_SCHEMA = "workbench.bench.fit/1"

#: Timed steps, in order.
STEPS = ("frf", "identify", "modal", "fit_1", "fit_2")

#: The scored models, in order, and their labels.
ROWS = {"ort": "ORT (workbench, order 16)", "modal": "modal conversion of ORT",
        "fit_1": "fit to the estimate (CasADi)", "fit_2": "refined fit on the FRF (CasADi)"}

#: Datasets in scope (periodic, closed loop) and those out of scope with the reason.
IN_SCOPE = ("default", "noisy")
OUT_OF_SCOPE = {"white": "non-periodic excitation: no nonparametric FRF for the refinement",
                "robot_arm": "measured open-loop SISO record without the stage's structure or a periodic FRF"}


@dataclass(frozen=True)
class FitBenchConfig:
    """Settings of one fit-benchmark run (recorded in the results)."""

    order: int = 16
    datasets: tuple[str, ...] = IN_SCOPE
    seed: int = 0


def workbench_dataset(ds: BenchDataset):
    """The :class:`workbench.data.Dataset` of a benchmark dataset (``r`` at the plant input)."""
    from workbench.data import Dataset

    return Dataset(fs=float(ds.fs), r=ds.r, u=ds.u, y=ds.y, period=int(ds.period), r_entry="input",
                   metadata=dict(ds.metadata))


def run_chain(ds: BenchDataset, order: int | None = 16) -> dict:
    """Run FRF, ORT, modal conversion and both fits on ``ds``; the objects and step times (s).

    Returns a dict with ``frf``, ``identified``, ``conversion``, ``start``, ``notes``,
    ``result`` (the :class:`workbench.fit.FitResult`) and ``seconds`` (keys :data:`STEPS`, plus
    ``fit_wall``: ``fit_modal`` as a whole, including building the CasADi problems, and ``start``:
    :func:`starting_model`).
    """
    from workbench.fit import fit_modal, starting_model
    from workbench.frf import estimate_frf
    from workbench.identify import identify_ort
    from workbench.modal import to_modal

    data = workbench_dataset(ds)
    sec: dict[str, float] = {}
    t0 = time.perf_counter()
    frf = estimate_frf(data)
    sec["frf"] = time.perf_counter() - t0
    t0 = time.perf_counter()
    est = identify_ort(data, order)
    sec["identify"] = time.perf_counter() - t0
    t0 = time.perf_counter()
    conv = to_modal(est.model, rigid_tol_hz=est.rigid_tol_hz, warn=False)
    sec["modal"] = time.perf_counter() - t0
    t0 = time.perf_counter()
    start, notes = starting_model(conv.modal, frf, ds.fs)
    sec["start"] = time.perf_counter() - t0
    t0 = time.perf_counter()
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        result = fit_modal(est, frf, start=start, fs=ds.fs)
    sec["fit_wall"] = time.perf_counter() - t0
    sec["fit_1"] = float(result.reports[0].seconds)
    sec["fit_2"] = float(result.reports[-1].seconds)
    return dict(frf=frf, identified=est, conversion=conv, start=start, notes=list(notes), result=result,
                seconds=sec, warnings=[str(w.message) for w in caught])


def rigid_b_error(model, truth) -> float | None:
    """Worst rigid row of ``||H_i - H0_i|| / ||H0_i||``, ``H = c_q[:, rigid] b[rigid]`` (see module doc).

    ``None`` when the model has no rigid modes.
    """
    rig, rig0 = model.indices("rigid"), truth.indices("rigid")
    if rig.size == 0:
        return None
    H = model.c_q[:, rig] @ model.b[rig]
    H0 = truth.c_q[:, rig0] @ truth.b[rig0]
    return float(np.max(np.linalg.norm(H - H0, axis=1) / np.linalg.norm(H0, axis=1)))


def score_modal(model, ds: BenchDataset, truth, true_hz, true_zeta) -> dict:
    """:func:`score_closed_loop` of a continuous modal model (ZOH at ``ds.fs``) plus its rigid b-row error."""
    d = model.to_statespace().c2d(1.0 / ds.fs)
    out = score_closed_loop(dict(A=d.A, B=d.B, C=d.C, D=d.D), ds, true_hz, true_zeta)
    out["rigid_b_error"] = rigid_b_error(model, truth)
    out["n_modes"] = int(model.n_modes)
    out["n_rigid"] = int(model.indices("rigid").size)
    return out


def _uncertainty(result, true_hz, true_zeta) -> list[dict]:
    """Fitted flexible modes matched to the true ones: value, reported std, actual error."""
    m = result.model
    fl = m.indices("flexible")
    f_std, z_std = result.frequency_hz_std, result.damping_ratio_std
    out = []
    used: set[int] = set()
    for f0, z0 in zip(true_hz, true_zeta):
        cand = [i for i in fl if i not in used]
        if not cand:
            out.append(dict(true_hz=float(f0), true_zeta=float(z0), mode=None))
            continue
        i = min(cand, key=lambda j: abs(m.frequency_hz[j] - f0))
        used.add(i)
        df, dz = float(m.frequency_hz[i] - f0), float(m.zeta[i] - z0)
        out.append(dict(true_hz=float(f0), true_zeta=float(z0), mode=m.mode_names[i],
                        frequency_hz=float(m.frequency_hz[i]), frequency_hz_std=float(f_std[i]),
                        frequency_error_hz=df, frequency_z=float(df / f_std[i]) if f_std[i] > 0 else None,
                        damping_ratio=float(m.zeta[i]), damping_ratio_std=float(z_std[i]), damping_error=dz,
                        damping_z=float(dz / z_std[i]) if z_std[i] > 0 else None))
    return out


def score_chain(chain: dict, ds: BenchDataset) -> dict:
    """Scores of the four models of :func:`run_chain` against ``ds.truth`` (the stage's modal model)."""
    from workbench.models import paper_model

    truth = paper_model()
    fl = truth.indices("flexible")
    true_hz, true_zeta = truth.frequency_hz[fl], truth.zeta[fl]
    est = chain["identified"].model
    res = chain["result"]
    rows = {"ort": score_closed_loop(dict(A=est.A, B=est.B, C=est.C, D=est.D), ds, true_hz, true_zeta)}
    rows["ort"]["rigid_b_error"] = None
    rows["ort"]["order"] = int(est.A.shape[0])
    z = np.linalg.eigvals(est.A).astype(complex)
    bad = z[np.abs(z) > 1.0 + 1e-9]
    rows["ort"]["unstable_poles_hz"] = sorted(float(f) for f in np.abs(np.log(bad)) * ds.fs / (2 * np.pi))
    rows["ort"]["rigid_tol_hz"] = float(chain["identified"].rigid_tol_hz)
    rows["modal"] = score_modal(chain["conversion"].modal, ds, truth, true_hz, true_zeta)
    rows["fit_1"] = score_modal(res.history[0], ds, truth, true_hz, true_zeta)
    rows["fit_2"] = score_modal(res.model, ds, truth, true_hz, true_zeta)
    sec = chain["seconds"]
    rows["ort"]["seconds"] = sec["identify"]
    rows["modal"]["seconds"] = sec["modal"]
    rows["fit_1"]["seconds"] = sec["fit_1"]
    rows["fit_2"]["seconds"] = sec["fit_2"]
    for k, lab in ROWS.items():
        rows[k]["label"] = lab
    for k, rep in zip(("fit_1", "fit_2"), res.reports):
        rows[k]["report"] = rep.as_dict()
    return dict(rows=rows, uncertainty=_uncertainty(res, true_hz, true_zeta),
                start_notes=chain["notes"], fit_warnings=chain["warnings"], converged=bool(res.converged),
                seconds=dict(sec), frf_lines=int(np.asarray(chain["frf"].f_hz).size))


def peer_rows(identification_doc: dict | None, name: str) -> dict:
    """The peers' results on dataset ``name`` from the identification benchmark's document (ORT excluded)."""
    if not identification_doc:
        return {}
    for d in identification_doc.get("datasets", []):
        if d.get("name") == name:
            keep = ("label", "record", "modes", "max_frequency_error", "max_damping_error", "frf_error_rigid_1_20hz",
                    "frf_error_flex_20_3000hz", "seconds", "error", "skipped")
            return {m: {k: r.get(k) for k in keep if k in r} for m, r in d["results"].items() if m != "ort"}
    return {}


def _peer_meta(identification_doc: dict | None, ds: BenchDataset) -> dict:
    if not identification_doc:
        return dict(source=None)
    for d in identification_doc.get("datasets", []):
        if d.get("name") == ds.name:
            same = (d.get("n_samples") == ds.n_samples and d.get("n_experiments") == ds.n_experiments
                    and d.get("period") == ds.period and d.get("description") == ds.description)
            ort = d["results"].get("ort") or {}
            return dict(source="bench/results/identification.json", created=identification_doc.get("created"),
                        same_dataset=bool(same), ort_frf_error_rigid_1_20hz=ort.get("frf_error_rigid_1_20hz"),
                        ort_frf_error_flex_20_3000hz=ort.get("frf_error_flex_20_3000hz"))
    return dict(source=None)


def fit_benchmark(cfg: FitBenchConfig = FitBenchConfig(), *, datasets: Iterable[BenchDataset] | None = None,
                  identification_doc: dict | None = None, progress: Callable[[str], None] | None = None) -> dict:
    """Run the fit benchmark on every in-scope dataset; return the results document.

    ``datasets`` overrides the generated ones (the smoke test passes a small one);
    ``identification_doc`` is the identification benchmark's document whose peer rows are
    copied beside each dataset's results.
    """
    from .identification import _versions

    if datasets is None:
        names = tuple(n for n in cfg.datasets if n in IN_SCOPE)
        datasets = simulated_datasets(cfg.seed, names=names) if names else []
    doc = dict(schema=FIT_SCHEMA, created=_dt.datetime.now(_dt.UTC).isoformat(timespec="seconds"),
               machine=dict(platform=platform.platform(), python=platform.python_version(), versions=_versions()),
               settings=dict(order=cfg.order, seed=cfg.seed, bands={k: list(v) for k, v in BANDS.items()},
                             steps=list(STEPS)),
               out_of_scope=dict(OUT_OF_SCOPE), datasets=[])
    for ds in datasets:
        if not ds.period or ds.truth is None:
            doc["out_of_scope"][ds.name] = "needs a periodic simulated dataset (FRF and truth)"
            continue
        if progress:
            progress(f"fit benchmark: {ds.name}")
        entry = ds.summary()
        chain = run_chain(ds, cfg.order)
        entry.update(score_chain(chain, ds))
        entry["peers"] = peer_rows(identification_doc, ds.name)
        entry["peers_from"] = _peer_meta(identification_doc, ds)
        doc["datasets"].append(entry)
    return doc


# ---------------------------------------------------------------------------------------------
# Markdown
# ---------------------------------------------------------------------------------------------
def _pct(x, digits: int = 3) -> str:
    return "-" if x is None else f"{100 * x:.{digits}g}"


def _num(x, fmt: str = ".3g") -> str:
    return "-" if x is None else format(x, fmt)


def _row(cells) -> str:
    return "| " + " | ".join(str(c) for c in cells) + " |"


def _mode_cells(r: dict) -> list[str]:
    me = []
    for m in (r.get("modes") or [])[:2]:
        me += [_pct(m.get("frequency_error")), _pct(m.get("damping_error"))]
    return me + ["-"] * (4 - len(me))


def _dataset_table(d: dict) -> list[str]:
    hdr = ["model", "f1 err %", "zeta1 err %", "f2 err %", "zeta2 err %", "rigid b err % (worst row)",
           "FRF err 1-20 Hz %", "FRF err 20 Hz-3 kHz %", "time s"]
    lines = [_row(hdr), _row(["---"] * len(hdr))]
    for key, r in d["rows"].items():
        label = f"**{r['label']}**" + (" (unstable)" if r.get("stable") is False else "")
        rb = "no rigid modes" if r.get("n_rigid") == 0 else _pct(r.get("rigid_b_error")) if key != "ort" else "n/a"
        lines.append(_row([label, *_mode_cells(r), rb,
                           _pct(r.get("frf_error_rigid_1_20hz")), _pct(r.get("frf_error_flex_20_3000hz")),
                           _num(r.get("seconds"))]))
    for name, r in d.get("peers", {}).items():
        if r.get("skipped") or r.get("error"):
            why = r.get("skipped") or f"failed: {str(r['error'])[:60]}"
            lines.append(_row([f"{r.get('label', name)} (peer)", *["-"] * 7, why]))
            continue
        lines.append(_row([f"{r.get('label', name)} (peer, {r.get('record', {}).get('samples', '?')} samples)",
                           *_mode_cells(r), "n/a", _pct(r.get("frf_error_rigid_1_20hz")),
                           _pct(r.get("frf_error_flex_20_3000hz")), _num(r.get("seconds"))]))
    return lines


def _steps_table(doc: dict) -> list[str]:
    hdr = ["dataset", "FRF s", "identify s", "modal s", "start s", "fit 1 s", "fit 2 s", "fit_modal wall s",
           "fit 1 iterations", "fit 2 iterations", "converged"]
    lines = [_row(hdr), _row(["---"] * len(hdr))]
    for d in doc["datasets"]:
        s = d["seconds"]
        it = [d["rows"][k].get("report", {}).get("iterations", "-") for k in ("fit_1", "fit_2")]
        lines.append(_row([d["name"], *(_num(s.get(k)) for k in ("frf", "identify", "modal", "start", "fit_1",
                                                                     "fit_2", "fit_wall")), *it,
                           "yes" if d["converged"] else "no"]))
    return lines


def _uncertainty_table(doc: dict) -> list[str]:
    hdr = ["dataset", "mode", "f fitted Hz", "f error Hz", "f std Hz", "f error / std", "zeta fitted",
           "zeta error", "zeta std", "zeta error / std"]
    lines = [_row(hdr), _row(["---"] * len(hdr))]
    for d in doc["datasets"]:
        for u in d["uncertainty"]:
            if u.get("mode") is None:
                lines.append(_row([d["name"], f"{u['true_hz']:g} Hz", *["-"] * 8]))
                continue
            lines.append(_row([d["name"], f"{u['true_hz']:g} Hz ({u['mode']})", f"{u['frequency_hz']:.4f}",
                               _num(u["frequency_error_hz"], ".2e"), _num(u["frequency_hz_std"], ".2e"),
                               _num(u["frequency_z"], ".2f"), f"{u['damping_ratio']:.6f}",
                               _num(u["damping_error"], ".2e"), _num(u["damping_ratio_std"], ".2e"),
                               _num(u["damping_z"], ".2f")]))
    return lines


def render_fit_markdown(doc: dict) -> str:
    """The fit benchmark's section of ``docs/benchmarks.md`` from its results document."""
    s = doc["settings"]
    out = [
        "## Structured modal fit: ORT, modal conversion and the CasADi fits against the truth",
        "",
        f"Generated from `bench/results/fit.json` (`python -m bench.run --only fit`, in-process). "
        f"Run {doc['created']} on {doc['machine']['platform']} (Python {doc['machine']['python']}).",
        "",
        f"On each periodic dataset the workbench's chain runs once: the nonparametric FRF, ORT at order "
        f"{s['order']} (the identification benchmark's setting), its modal conversion "
        "(`to_modal(est.model, rigid_tol_hz=est.rigid_tol_hz)`), the starting model "
        "(`workbench.fit.pipeline.starting_model`) and `fit_modal`: the fit to the estimate's response "
        "(fit 1) and its refinement on the measured FRF (fit 2). Every model is scored like the "
        "identification benchmark (its ZOH discretization against the true stage's; FRF error the mean "
        "over the band of ||G - G_true||_F / ||G_true||_F). The rigid b error is the worst row of "
        "||H_i - H0_i|| / ||H0_i|| with H = c_q[:, rigid] b[rigid] the rigid-body compliance (= the b rows "
        "of eq. (24) for unit rigid output columns, as in the truth and the fits); n/a for unstructured "
        "models. Peer rows (marked *peer*) are copied from `bench/results/identification.json` for the same "
        "datasets (not rerun; their times are from isolated processes, the workbench rows' from this one).",
        "",
        "Out of scope: " + "; ".join(f"`{k}` ({v})" for k, v in doc.get("out_of_scope", {}).items()) + ".",
        "",
    ]
    for d in doc["datasets"]:
        out += [f"### Dataset `{d['name']}` (fit)", ""]
        out += _dataset_table(d)
        ort = d["rows"]["ort"]
        if ort.get("unstable_poles_hz"):
            f_un = ort["unstable_poles_hz"]
            out += ["", f"(unstable): a pole outside the unit circle. ORT's {len(f_un)} unstable poles lie at "
                    f"{min(f_un):.3g}-{max(f_un):.3g} Hz (the estimate's rigid-body tolerance is "
                    f"{ort['rigid_tol_hz']:.3g} Hz: the conversion takes poles within it as rigid modes)."]
        pf = d.get("peers_from", {})
        if pf.get("source"):
            out += ["", f"Peers from the identification run of {pf.get('created')}"
                    + ("" if pf.get("same_dataset") else " (WARNING: that run's dataset summary differs)")
                    + f"; ORT in that run: FRF err {_pct(pf.get('ort_frf_error_rigid_1_20hz'))} % (1-20 Hz), "
                    f"{_pct(pf.get('ort_frf_error_flex_20_3000hz'))} % (20 Hz-3 kHz)."]
        if d.get("start_notes"):
            out += ["", "Starting model: " + "; ".join(d["start_notes"]) + "."]
        out.append("")
    out += ["### Step times", "", *_steps_table(doc), "",
            "Fit 1 and fit 2 are the solvers' own times; `fit_modal` wall adds building the CasADi problems "
            "and the uncertainty; start is `starting_model`.", "",
            "### Refined fit: reported standard deviations against the actual errors", "",
            *_uncertainty_table(doc), "",
            "Errors are fitted minus true; the standard deviations are the fit's (from the Jacobian at the "
            "optimum, scaled by the chi^2 per degree of freedom). |error / std| well above 2-3 means the "
            "reported uncertainty understates the actual error (bias, e.g. from the FRF's leakage or the "
            "closed-loop noise correlation, is not in it).", ""]
    return "\n".join(out) + "\n"
