"""The gap workflow: residual analysis, candidate effects, selection, the augmented model.

:func:`find_gap` compares a nominal model (by default the simulation's: the paper's stage
without effects) with a periodic closed-loop dataset and returns a :class:`GapResult`: the
effects it names, one after the other, with their parameters and standard deviations, the
candidates' scores in every round, and the gap before and after.
"""

from __future__ import annotations

import dataclasses
import time
from dataclasses import dataclass, field
from typing import Any, Literal

import numpy as np

from .. import effects as fx
from ..errors import ConfigError, DatasetError
from ..frf import FRF, estimate_frf
from ..models import ModalModel, StateSpaceModel, paper_model
from ..stage import Stage
from .candidates import LINEAR_EFFECTS, Context, linear_candidates, stage_response
from .check import FinalCheck, final_check, plausibility
from .lines import GapLines, record_noise
from .nonlinear import NONLINEAR_EFFECTS, NonlinearFinding, nonlinear_analysis
from .residuals import ResidualAnalysis, residual_analysis
from .search import CandidateFit, fit_candidate, joint_refit, select

__all__ = ["GapSettings", "GapResult", "Finding", "find_gap", "measured_lines", "EFFECT_NAMES", "CANDIDATE_NAMES"]

#: The candidate effects of the library.
#: Candidates that describe the whole loop (not one input, output or mode): named at most once.
ONCE = ("time_delay", "actuator_lag", "sensor_crosstalk")
CANDIDATE_NAMES = ("extra_mode", "time_delay", "actuator_lag", "parasitic_stiffness", "sensor_crosstalk", "gain_error",
                   "mode_shift", "input_delay", "input_lag", "sensor_gain", "friction", "force_ripple", "quantization")
#: Every name the workflow can give: the candidates, ``unexplained`` (the nominal model does not fit
#: and no candidate explains why) and ``none`` (last).
EFFECT_NAMES = CANDIDATE_NAMES + ("unexplained", "none")


@dataclass(frozen=True, kw_only=True)
class GapSettings:
    """Settings of :func:`find_gap` (keyword-only).

    Parameters
    ----------
    alpha : float
        Significance level of a round (split over its candidates, Bonferroni).
    max_effects : int
        Rounds at most (effects found one after the other).
    effects : tuple of str
        Candidate effects tried (default: the whole library).
    band_hz : (float, float), optional
        Lines used (default: every excited line).
    max_delay_samples : float
        Largest delay tried, in samples.
    max_mode_shift : float
        Largest relative frequency shift of a flexible mode tried.
    max_parasitic_hz : float
        Largest parasitic suspension frequency tried.
    noise : {"record", "spread"}
        The noise model of the search: from the record's bins between the excited lines
        (``"record"``, right under a leaking disturbance; needs the dataset) or from the
        period-to-period spread (``"spread"``, the default; also used when only an FRF is
        given). The final check uses the record's whenever the dataset is given.
    """

    alpha: float = 0.001
    max_effects: int = 3
    effects: tuple[str, ...] = CANDIDATE_NAMES
    band_hz: tuple[float, float] | None = None
    max_delay_samples: float = 8.0
    max_mode_shift: float = 0.15
    max_parasitic_hz: float = 100.0
    noise: Literal["record", "spread"] = "spread"

    def __post_init__(self) -> None:
        if not 0 < self.alpha < 1:
            raise ConfigError(f"alpha: expected a level in (0, 1), got {self.alpha!r}")
        if not isinstance(self.max_effects, int) or self.max_effects < 1:
            raise ConfigError(f"max_effects: expected an integer >= 1, got {self.max_effects!r}")
        effects = (self.effects,) if isinstance(self.effects, str) else tuple(self.effects)
        bad = [e for e in effects if e not in CANDIDATE_NAMES]
        if bad or not effects:
            raise ConfigError(f"effects: expected names from {', '.join(CANDIDATE_NAMES)}, got {list(effects)}")
        object.__setattr__(self, "effects", effects)
        for name in ("max_delay_samples", "max_mode_shift", "max_parasitic_hz"):
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and v > 0):
                raise ConfigError(f"{name}: expected a number > 0, got {v!r}")
        if self.noise not in ("record", "spread"):
            raise ConfigError(f"noise: expected 'record' or 'spread', got {self.noise!r}")
        if not self.max_mode_shift < 1:
            raise ConfigError(f"max_mode_shift: expected < 1, got {self.max_mode_shift}")


@dataclass(frozen=True, eq=False)
class Finding:
    """One effect named: its library name, stage effect, parameters and their standard deviations."""

    name: str
    effect: fx.Effect
    parameters: dict
    parameter_std: dict
    lr: float
    p_value: float
    score: float
    round: int

    def as_dict(self) -> dict:
        return {"effect": self.name, "parameters": self.parameters, "parameter_std": self.parameter_std,
                "lr": float(self.lr), "p_value": float(self.p_value), "score": float(self.score),
                "stage_effect": self.effect.to_text()}


@dataclass(frozen=True, eq=False)
class GapResult:
    """What :func:`find_gap` found (see :meth:`as_dict` for the JSON form)."""

    findings: tuple[Finding, ...]
    rounds: tuple[tuple[dict, ...], ...]
    gap_before: dict
    gap_after: dict
    nominal: ModalModel
    lines: GapLines = field(repr=False)
    before: ResidualAnalysis = field(repr=False)
    after: ResidualAnalysis = field(repr=False)
    nonlinear: Any = field(repr=False)
    settings: GapSettings = field(repr=False)
    seconds: float = 0.0
    notes: tuple[str, ...] = ()
    check: FinalCheck | None = field(default=None, repr=False)

    @property
    def explained(self) -> bool | None:
        """The final check's verdict: the residual is noise and every effect found is plausible
        (None: not tested, after a nonlinear force)."""
        return None if self.check is None else self.check.explained

    @property
    def effect(self) -> str:
        """The first effect named; ``"unexplained"`` when nothing is significant but the nominal
        model fails the final check; ``"none"`` when it passes."""
        if self.findings:
            return self.findings[0].name
        return "unexplained" if self.check is not None and not self.check.explained else "none"

    @property
    def effects(self) -> tuple[str, ...]:
        return tuple(f.name for f in self.findings)

    @property
    def stage(self) -> Stage:
        """The nominal model with every effect found, as a simulated stage."""
        return Stage(self.nominal, tuple(f.effect for f in self.findings))

    def augmented_model(self) -> StateSpaceModel:
        """The continuous-time linear model with the effects found (delay as ``input_delay``,
        an actuator lag as extra states, crosstalk and gains in ``C`` and ``B``)."""
        return self.stage.linear_model()

    def augmented_modal(self) -> ModalModel | None:
        """The augmented model in the paper's modal form, or None when an effect found is not of
        that form (an actuator lag adds non-modal states)."""
        if any(isinstance(f.effect, fx.ActuatorLowpass) for f in self.findings):
            return None
        return self.stage.linear_modal()

    def response(self, f_hz, *, augmented: bool = True) -> np.ndarray:
        """ZOH response at ``f_hz`` of the augmented (or the nominal) model."""
        effects = tuple(f.effect for f in self.findings) if augmented else ()
        return stage_response(self.nominal, effects, np.asarray(f_hz, float), 1.0 / self.lines.fs)

    def as_dict(self) -> dict:
        first = self.findings[0] if self.findings else None
        return {
            "effect": self.effect,
            "parameters": first.parameters if first else {},
            "parameter_std": first.parameter_std if first else {},
            "effects": [f.as_dict() for f in self.findings],
            "gap_before": self.gap_before,
            "gap_after": self.gap_after,
            "candidates": list(self.rounds[0]) if self.rounds else [],
            "rounds": [list(r) for r in self.rounds],
            "nonlinear": self.nonlinear.as_dict() if self.nonlinear is not None else None,
            "explained": self.explained,
            "check": None if self.check is None else self.check.as_dict(),
            "alpha": self.settings.alpha,
            "seconds": float(self.seconds),
            "notes": list(self.notes),
        }


def _gap(lines: GapLines, G: np.ndarray, n_params: int) -> dict:
    return {"normalised_residual": float(lines.normalised(G, n_params)),
            "p_value": float(lines.consistency(G, n_params)),
            "frf_error": float(lines.frf_error(G))}


def _check_model(model, lines: GapLines) -> ModalModel:
    if model is None:
        model = paper_model()
    if not isinstance(model, ModalModel):
        raise ConfigError(f"model: expected a ModalModel (the nominal modal model), got {type(model).__name__}")
    if (model.n_outputs, model.n_inputs) != (lines.l, lines.m):
        raise DatasetError(f"data: expected {model.n_outputs} outputs and {model.n_inputs} inputs like the model, "
                           f"got {lines.l} and {lines.m}")
    return model


def measured_lines(data, model: ModalModel | None = None, *, band_hz=None, noise: str = "record",
                   frf: FRF | None = None) -> tuple[ModalModel, GapLines, GapLines | None]:
    """The measured lines of ``data`` (a dataset or an FRF) for the gap analysis.

    Returns ``(model, lines, record_lines)``: the nominal model checked against the data
    (default: the paper's stage), the lines with the noise model ``noise`` (``"record"``: from
    the record's bins between the excited lines, only with a dataset; else the period spread),
    and the lines with the record's noise (None for an FRF).
    """
    dataset = None if isinstance(data, FRF) else data
    if frf is None:
        frf = data if dataset is None else estimate_frf(dataset)
    lines = GapLines(frf, band_hz)
    model = _check_model(model, lines)
    record = None
    if dataset is not None:
        if dataset.r is not None:
            lines = lines.with_reference(dataset)
        Ce, nu, E_next = record_noise(dataset, lines, lambda f: stage_response(model, (), f, 1.0 / lines.fs))
        record = lines.with_record_noise(Ce, nu, E_next)
        if noise == "record":
            lines = record
    return model, lines, record


def find_gap(data, model: ModalModel | None = None, *, settings: GapSettings | None = None,
             progress: bool = False) -> GapResult:
    """Find where ``model`` and the measured ``data`` disagree and name the missing effects.

    Parameters
    ----------
    data : Dataset or FRF
        A periodic closed-loop (or open-loop) multisine dataset, or its FRF from
        :func:`workbench.frf.estimate_frf`; the time-domain checks of the nonlinear effects
        (quantization, friction, force ripple) need the dataset.
    model : ModalModel, optional
        The nominal model (default: the paper's stage, as the workbench simulates it without
        effects).
    settings : GapSettings, optional
    progress : bool
        Show a progress bar over the candidates.

    Returns
    -------
    GapResult
    """
    t0 = time.perf_counter()
    settings = settings or GapSettings()
    if not isinstance(settings, GapSettings):
        raise ConfigError(f"settings: expected GapSettings, got {type(settings).__name__}")
    frf = data if isinstance(data, FRF) else estimate_frf(data)
    dataset = None if isinstance(data, FRF) else data
    model, lines, check_lines = measured_lines(frf if dataset is None else dataset, model, band_hz=settings.band_hz,
                                               noise=settings.noise, frf=frf)
    notes: list[str] = []
    if lines.noise == "spread":
        notes.append("noise: the period-to-period spread (it overstates the noise of the period means under a "
                     "leaking disturbance)")
    G0 = stage_response(model, (), lines.f_hz, 1.0 / lines.fs)
    before = residual_analysis(lines, G0, model)
    findings: list[Finding] = []
    fits: list[CandidateFit] = []
    rounds: list[tuple[dict, ...]] = []
    nonlinear = None
    stop_linear = False
    wanted_nl = tuple(e for e in settings.effects if e in NONLINEAR_EFFECTS)
    if wanted_nl:
        nonlinear = nonlinear_analysis(frf, dataset, model, alpha=settings.alpha, effects=wanted_nl)
        for k, nl in enumerate(nonlinear.findings):
            findings.append(_nl_finding(nl, k))
            stop_linear = stop_linear or nl.name in ("friction", "force_ripple")
        if nonlinear.candidates:
            rounds.append(tuple(nonlinear.candidates))
        if stop_linear:
            notes.append(f"{findings[-1].name}: a nonlinear force changes the best linear approximation of the "
                         f"plant; the linear candidates were not tested on its residual")
    wanted = tuple(e for e in settings.effects if e in LINEAR_EFFECTS)
    base_found: tuple = tuple(f.effect for f in findings if f.effect.group in ("modal", "actuator"))
    while wanted and not stop_linear and len(findings) < settings.max_effects:
        found = base_found + tuple(f.effect for f in fits)
        G = stage_response(model, found, lines.f_hz, 1.0 / lines.fs)
        ctx = Context(lines, model, found, G)
        cost0 = lines.cost(G)
        cands = linear_candidates(ctx, effects=wanted, max_delay_samples=settings.max_delay_samples,
                                  max_mode_shift=settings.max_mode_shift, max_parasitic_hz=settings.max_parasitic_hz,
                                  alpha=settings.alpha)
        level = settings.alpha / max(len(cands), 1)
        it = cands
        if progress:
            from tqdm.auto import tqdm

            it = tqdm(cands, desc=f"gap round {len(rounds) + 1}", unit="candidate", leave=False)
        round_fits = [fit_candidate(ctx, c, cost0, level=level) for c in it]
        winner = select(round_fits)
        rounds.append(tuple(sorted((f.as_dict() for f in round_fits), key=lambda d: -d["score"])))
        if winner is None:
            break
        fits.append(winner)
        findings.append(Finding(winner.name, winner.effect, winner.parameters, winner.parameter_std, winner.lr,
                                winner.p_value, winner.score, len(rounds)))
        if winner.name in ONCE:
            # one effect of the whole loop: found once (its parameters are refined jointly below;
            # the sparse crosstalk chose its entries itself), never a second copy of it
            wanted = tuple(e for e in wanted if e != winner.name)
        if len(fits) > 1:
            # the effects found so far refined together before the next round: the first one was
            # fitted while the second was missing, and what it got wrong must not pass for a third
            ctx0 = Context(lines, model, base_found, stage_response(model, base_found, lines.f_hz, 1.0 / lines.fs))
            joint = joint_refit(ctx0, fits)
            cuts = np.cumsum([0] + [f.candidate.n_params for f in fits])
            fits = [dataclasses.replace(f, x=joint.x[a:b], effect=e)
                    for f, a, b, e in zip(fits, cuts[:-1], cuts[1:], joint.effects)]
    n_params = sum(f.candidate.n_params for f in fits)
    if len(fits) > 1:
        ctx0 = Context(lines, model, base_found, stage_response(model, base_found, lines.f_hz, 1.0 / lines.fs))
        joint = joint_refit(ctx0, fits)
        lin = [i for i, f in enumerate(findings) if f.name in LINEAR_EFFECTS]
        for i, e, p, s in zip(lin, joint.effects, joint.parameters, joint.parameter_std):
            f = findings[i]
            findings[i] = Finding(f.name, e, p, s, f.lr, f.p_value, f.score, f.round)
    effects_found = tuple(f.effect for f in findings)
    G1 = stage_response(model, effects_found, lines.f_hz, 1.0 / lines.fs)
    after = residual_analysis(lines, G1, model)
    check = None
    if stop_linear:
        notes.append("final check: not run after a nonlinear force (the linear check does not apply)")
    else:
        cl = check_lines if check_lines is not None else lines
        windows, n_win, level = final_check(cl, stage_response(model, effects_found, cl.f_hz, 1.0 / cl.fs),
                                            alpha=settings.alpha)
        flags = plausibility(fits, lines)
        # with the record, the distortion of every non-excited bin against the record's floor (the
        # detection-line gate's period-spread floor is too low under the leaking disturbance: it
        # flagged a linear plant); with only an FRF, the detection-line gate
        distorted = bool(nonlinear is not None and (nonlinear.band_distorted if dataset is not None
                                                    else nonlinear.distorted)
                         and not nonlinear.findings)
        check = FinalCheck(not windows and not flags and not distorted, windows, flags, n_win, level, distorted)
        stiff = [f.name for f in findings if f.name in ("parasitic_stiffness", "mode_shift", "gain_error")]
        if distorted and stiff:
            notes.append(f"{stiff[0]} with distortion on the non-excited bins: possibly amplitude-dependent "
                         "(nonlinear_stiffness, saturation, dead_zone); measure a second level and compare them "
                         "(workbench gap LOW --compare HIGH)")
        if not check.explained:
            what = "the effects found are the best partial explanation" if findings else "no candidate explains it"
            why = [f"the residual stays in {check.where}"] if windows else []
            why += [f"{f['effect']}: {f['reason']}" for f in flags]
            why += ["the non-excited bins show distortion"] if distorted else []
            notes.append(f"unexplained ({what}): " + "; ".join(why))
    return GapResult(tuple(findings), tuple(rounds), _gap(lines, G0, 0), _gap(lines, G1, n_params), model, lines,
                     before, after, nonlinear, settings, time.perf_counter() - t0, tuple(notes), check)


def _nl_finding(nl: NonlinearFinding, k: int) -> Finding:
    return Finding(nl.name, nl.effect, nl.parameters, nl.parameter_std, nl.statistic, nl.p_value, nl.statistic, 0)
