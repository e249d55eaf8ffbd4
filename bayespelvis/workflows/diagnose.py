"""``diagnose``: is something missing, where, which physics, and does adding it explain the recording?

Composes :mod:`bayespelvis.diagnose` with the updating search and the identification tools:

1. lines: every k-th line of the recording (at most ``max_lines``; the 0.05 Hz
   recording's 11001 lines -> every 19th, 579 lines), in the model file's band
   when its ``[model] lines`` gives one, stated in the result;
2. noise: the file's ``g`` (UFF ID line), else the model-free estimate of the
   consistency test (:mod:`bayespelvis.diagnose.consistency`) -- never the misfit;
3. the baseline fit: the global search of the model's default version within its priors' supports
   (:func:`_first_fit`); when the first round detects a mismatch, run again on the lines about the recording's
   resonance peaks, alone and with the diagnosis lines (:func:`_peak_fit`), then with its modes hopped to the
   recording's identified poles and residual peaks (:func:`_mode_hops`);
4. rounds (at most ``max_rounds``): screen every candidate, simulate the null,
   detect; if detected, refit the leading families, accept the best by
   evidence if it explains the misfit, and start again from the extended model;
5. modes: the model's modes at the first and the last fit against the modes the
   identification tools find in the recording (frequency, damping, MAC).
"""

from __future__ import annotations

import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field, replace
from typing import Any

import numpy as np
from numpy.typing import NDArray

from bayespelvis.bayes.evidence import Evidence, nested_log_evidence_box
from bayespelvis.bayes.likelihood import match_outputs
from bayespelvis.bayes.posterior import MapResult, Posterior
from bayespelvis.diagnose.baseline import Baseline, baseline_state
from bayespelvis.diagnose.candidates import FAMILIES, SubCandidate, library
from bayespelvis.diagnose.consistency import Consistency, consistency_test
from bayespelvis.diagnose.detect import DEFAULT_ALPHA, Detection, NullDraws, detect, null_draws, omnibus_p_value
from bayespelvis.diagnose.localize import Bands, ResidualMap, cell_index, modal_bands, residual_map
from bayespelvis.diagnose.profile import profile_intervals
from bayespelvis.diagnose.screen import Screen, screen
from bayespelvis.diagnose.select import (
    LOG_BF_THRESHOLD,
    Refit,
    importance_check,
    map_fit,
    refit_candidate,
    refit_family,
    searched_start,
    with_importance,
    with_nested,
)
from bayespelvis.errors import BayespelvisError, DataError, ParameterError, first_line
from bayespelvis.frf.data import KIND_UNITS, FRFData, noise_line_scale
from bayespelvis.identify.results import IdentifiedModes
from bayespelvis.model.assembly import PelvisModel

__all__ = ["DiagnoseSettings", "Diagnosis", "Round", "diagnose"]

#: How :attr:`Diagnosis.skipped` names the refits of a later round skipped for time.
SKIPPED_LATER_REFITS = "the refits of the rounds after the first"
#: The optional step of the profile intervals (:func:`_with_intervals`).
PROFILES = "profile intervals of the named candidate's parameters"
#: The optional refit from a profile point above the accepted refit's MAP (:func:`_with_intervals`).
_REFIT_FROM_PROFILE = "a refit from a profile point above the named candidate's MAP"
#: That refit is expected to take this many of the longest profile fit: a fit of every parameter from a start
#: (1-5 s against a warm-started profile fit's 0.7 s, a resonator at 200 lines), its null fit, its verdict.
_REFIT_FITS = 10
#: A refit-derived baseline better by more than this (log posterior, nats) replaces the baseline fit.
_BASIN_NATS = 1.0
#: Baselines replaced so at most per diagnosis.
_MAX_RESTARTS = 2
#: Hops of a mode onto a residual peak tried at most in the second baseline search (a modal move and a local fit each).
_MAX_HOPS = 8
#: Probability of a false residual peak anywhere in the band (the peaks the hops go to).
_HOP_FALSE_PEAK = 0.05
#: A mode is moved onto a peak from (at least, at most) these relative distances, and from at least
#: ``_HOP_MIN_LINES`` lines (closer, its local fit reaches the peak; a low mode's peak line is up to one line
#: spacing, 1 % at 5 Hz, from its frequency).
_HOP_REACH = (2e-3, 0.1)
_HOP_MIN_LINES = 4
#: Residual power summed over this many lines on each side of a line (a sharp upper mode's band at 40 x noise).
_HOP_HALF_WINDOW = 3
#: What a hop that cannot be computed raises (the package's errors and LinAlgError are ValueErrors): the hop is dropped.
_HOP_ERRORS = (ValueError, FloatingPointError)
#: Unused lines from which an estimated g is taken (fewer: from every line).
_MIN_NOISE_LINES = 50
#: Draws of the fit's Gaussian approximation behind the modal table's SDs.
_MODE_DRAWS = 200
#: Refits whose Laplace evidence is checked by importance sampling (the final two).
_N_CHECKED = 2
#: Why a refit that passed the Bayes factor and its parameter's support was not accepted.
_MISFIT_LEFT = "the misfit is not back to the noise with it"
#: A named candidate's likelihood ratio against the baseline refitted from its basin must pass the chi-square of its
#: added parameters at this level (2 SD of one Gaussian parameter); a rule against a basin credited to the
#: candidate, not a test at that level (a resonator's frequency and damping are undefined at its null).
_SUPPORT_LEVEL = 0.9544997361036416  # chi2(1).cdf(4)
#: A refit whose log-likelihood gain over the baseline falls this many nats short of half its score statistic (the
#: gain the score test predicts to first order) has its modes hopped, as the first refit whose Bayes factor passes
#: does (:func:`_hop_refits`): a 0.9 g sensor mass at 40 x noise gained 7 nats from the baseline's basin, where half
#: its score statistic is 17 nats, and 40 from its hops; a resonator had been named instead (docs/diagnose.md).
_SHORTFALL_NATS = 3.0
#: Two candidates whose Bayes factors differ by less than this (nats; "not worth more than a bare mention",
#: Kass-Raftery) are not told apart by the data: the one with fewer added parameters is named. A 0.38 N/m support
#: stiffness at 3 x, paper noise: a resonator at its prior's 5 Hz bound, a spring to ground within the band,
#: ``log B = 7.2`` against the support's 6.9 (docs/diagnose.md).
_TIE_NATS = 1.0
_NOT_SUPPORTED = "its parameter is not away from its null (likelihood ratio) or is on a bound of its prior"
#: Lines on each side of a resonance peak in the second baseline search (0.6 Hz on a 0.05 Hz recording).
_PEAK_HALF_WIDTH = 12
#: An estimated noise below this fraction of the largest FRF is round-off: the recording carries no noise to test with.
_NOISE_FREE = 1e-10


@dataclass(frozen=True)
class DiagnoseSettings:
    """Settings of :func:`diagnose` (the defaults are the ones the docs validate).

    Attributes
    ----------
    max_lines : int
        Lines used for the fits and tests (every k-th line of the recording).
    n_boot : int
        Bootstrap draws of the null.
    alpha : float
        Stated false-alarm rate of the detection.
    q : float
        False-discovery rate of the residual map.
    max_rounds : int
        Candidates added one after another at most.
    n_refit : int
        Leading families refitted per round.
    seed : int
    identify : bool
        Compare the model's modes with the modes identified in the recording.
    peak_search : bool
        When the first round detects a mismatch, search the baseline fit a second time on the lines about the
        recording's resonance peaks, alone and with the diagnosis lines (:func:`_peak_fit`), then hop its modes to
        the recording's identified poles and residual peaks (:func:`_mode_hops`); in every round, hop the modes
        of the first refit whose Bayes factor passes and of the refits short of their score's gain before the
        verdicts (:func:`_hop_refits`), and give a refit
        that leaves misfit a second chance from a search on the peak lines with the diagnosis lines
        (:func:`_select`).
    time_budget_s : float or None
        Wall-clock seconds from the start after which no optional step starts (None, the default here: no limit,
        a result that does not depend on the machine's speed). The optional steps are the second baseline search,
        each move of the mode hops, a refit's second chance, and, not when they would end after it (each expected
        to take as long as the longest round so far), the search for a better baseline, a restart from one and
        the refits of the rounds after the first (:class:`_Budget`). The steps every verdict needs always run:
        the first fit, the first round, the leading refits and their verdicts, each later round's screen and
        misfit test (a misfit it detects is reported as remaining), the modal table and the final map. What was
        skipped is stated in the result (``time_budget`` of :meth:`Diagnosis.to_json`). The CLI's default, 8
        minutes, leaves 2 of the 10 minutes a 28 x 11001-line recording may take on 2 cores to the steps that
        always run (docs/diagnose.md).
    nested : bool
        Weigh the final two refits (the two of largest positive Bayes factor after the hops) and the baseline by
        nested sampling as well (dynesty in a box of +-8 Laplace SDs about each MAP,
        :func:`~bayespelvis.bayes.evidence.nested_log_evidence_box`); the decision then takes the nested-sampling
        Bayes factor. About a minute a model on 200 lines with 20 parameters, three times that on 600: off by
        default.
    """

    max_lines: int = 600
    n_boot: int = 1000
    alpha: float = DEFAULT_ALPHA
    q: float = 0.05
    max_rounds: int = 2
    n_refit: int = 3
    seed: int = 0
    identify: bool = True
    peak_search: bool = True
    nested: bool = False
    time_budget_s: float | None = None


class _Budget:
    """The wall-clock budget of a diagnosis' optional steps (:attr:`DiagnoseSettings.time_budget_s`).

    :meth:`spent` is asked before each optional step, with the time the step is expected to take; when it would
    end past the deadline it says so and records the step as skipped (each kind once, in the order first
    skipped). ``round_s``: the longest round so far, its screen and its refits (:func:`_rounds`), what a later
    round's refits or a restart are expected to take; ``aside_s``: the time the profile intervals took
    (:func:`_with_intervals`), which ``round_s`` leaves out. ``started``: when the diagnosis started.
    """

    def __init__(self, seconds: float | None) -> None:
        if seconds is not None and not (np.isfinite(seconds) and seconds >= 0):
            raise ParameterError(f"time_budget_s {seconds!r}: must be a finite number of seconds >= 0, or None")
        self.seconds = seconds
        self.started = time.monotonic()
        self.deadline = np.inf if seconds is None else self.started + seconds
        self.skipped: list[str] = []
        self.round_s = 0.0
        self.aside_s = 0.0

    def over(self, expected_s: float = 0.0) -> bool:
        """Whether a step of ``expected_s`` seconds would end past the deadline (nothing recorded)."""
        return time.monotonic() + expected_s >= self.deadline

    def spent(self, step: str, expected_s: float = 0.0) -> bool:
        """Whether ``step``, expected to take ``expected_s`` seconds, would end past the deadline (then it is
        recorded as skipped)."""
        if not self.over(expected_s):
            return False
        if step not in self.skipped:
            self.skipped.append(step)
        return True


def _spent(budget: _Budget | None, step: str, whole_round: bool = False, expected_s: float = 0.0) -> bool:
    """:meth:`_Budget.spent` for a step of ``expected_s`` seconds (as long as a round when ``whole_round``); never
    with no budget."""
    return budget is not None and budget.spent(step, budget.round_s if whole_round else expected_s)


@dataclass(frozen=True)
class Round:
    """One screen-detect-select round at one fit."""

    baseline: Baseline
    screen: Screen
    null: NullDraws
    detection: Detection
    map: ResidualMap
    family_p: dict[str, float]
    refits: tuple[Refit, ...] = ()
    accepted: Refit | None = None
    log_z: float = float("nan")
    rejected: dict[str, str] = field(default_factory=dict)  # family -> why its refit was not accepted

    def where(self, family: str) -> SubCandidate:
        """The family's refitted sub-candidate, or its best-scoring one when it was not refitted."""
        r = next((r for r in self.refits if r.candidate.family == family), None)
        return self.screen.candidates[self.screen.best_of(family)] if r is None else r.candidate


@dataclass(frozen=True)
class Diagnosis:
    """What :func:`diagnose` found (``to_json`` gives the ``--json`` object)."""

    consistency: Consistency
    rounds: tuple[Round, ...]
    verdict: str
    found: tuple[str, ...]
    g: float
    g_source: str
    lines: int
    final: Baseline
    modes: dict[str, Any] = field(default_factory=dict)
    final_map: ResidualMap | None = None  # the map at the final fit (the report's "after")
    time_budget_s: float | None = None
    skipped: tuple[str, ...] = ()  # optional steps not run for time (DiagnoseSettings.time_budget_s)
    elapsed_s: float = float("nan")  # wall-clock seconds the diagnosis took

    def to_json(self) -> dict[str, Any]:
        """The object of ``bayespelvis diagnose --json`` (SI units)."""
        first = self.rounds[0]
        cands = []
        refits = {r.candidate.family: r for rd in self.rounds[:1] for r in rd.refits}
        for fam in FAMILIES:
            if fam not in first.family_p:
                continue
            r = refits.get(fam)
            cands.append(
                {
                    "name": fam,
                    "score_p_value": first.family_p[fam],
                    "where": first.where(fam).label,
                    "log_bayes_factor": None if r is None else _nan_none(r.log_bayes_factor),
                    "log_bayes_factor_2x_prior": None if r is None else _nan_none(r.log_bayes_factor_2x),
                    "log_bayes_factor_savage_dickey": None
                    if r is None
                    else _nan_none(r.log_bayes_factor_savage_dickey),
                    "log_bayes_factor_importance": None if r is None else _nan_none(r.log_bayes_factor_importance),
                    "importance_reliable": None if r is None else bool(r.importance_reliable),
                    "importance_relative_ess": None
                    if r is None or r.importance is None
                    else _nan_none(r.importance.diagnostic),
                    "log_bayes_factor_nested": None if r is None else _nan_none(r.log_bayes_factor_nested),
                    # the one the decision took: nested sampling, else reliable importance sampling, else Laplace
                    "log_bayes_factor_decision": None if r is None else _nan_none(r.log_bayes_factor_decision),
                    "nested_log_z_err": None if r is None or r.nested is None else _nan_none(r.nested.log_z_err),
                    "nested_edge_mass": None if r is None or r.nested is None else _nan_none(r.nested.edge_mass),
                    "parameters": {} if r is None else {n: _parameter_json(r, n) for n in r.added},
                    "refit_converged": None if r is None else bool(r.map.success),
                    # a profile point above the MAP that the refit was not moved to (time, or its verdict)
                    "map_below_profile_point_nats": None if r is None else _nan_none(r.map_below_profile_nats),
                    "not_accepted_because": first.rejected.get(fam),
                }
            )
        return {
            "mismatch": {
                "detected": first.detection.detected,
                "p_value": first.detection.p_value,
                "p_omnibus": first.detection.p_omnibus,
                "p_scores": first.detection.p_scores,
                "channels": list(first.map.hot_channels()),
                "bands_hz": first.map.hot_bands_hz(),
                "consistency_p_value": _nan_none(self.consistency.p_value),
                "consistency_worst_channel": self._worst_channel(),
            },
            "missing_physics": self.verdict,
            "found": list(self.found),
            "candidates": cands,
            "bayes_factor_threshold": {"log": LOG_BF_THRESHOLD, "doubled_prior_width": "log B - k log 2"},
            "improvement": {
                "chi2_per_dof_before": first.baseline.chi2_per_dof(),
                "chi2_per_dof_after": self.final.chi2_per_dof(),
                "remaining_misfit": bool(self.rounds[-1].detection.detected and self.rounds[-1].accepted is None),
            },
            "baseline_at_prior_bound": list(_at_prior_bound(first.baseline)),
            "noise_g": self.g,
            "noise_g_source": self.g_source,
            "noise_g_unit": KIND_UNITS[self.final.model.spec.noise_kind],  # g is constant in FRFs of this kind
            "lines": self.lines,
            "alpha": first.detection.alpha,
            "modes": self.modes,
            "time_budget": {
                "seconds": self.time_budget_s,
                "elapsed_s": _nan_none(self.elapsed_s),
                # the deadline passed during the run (whether or not an optional step was left for it to skip)
                "reached": self.time_budget_s is not None and bool(self.elapsed_s >= self.time_budget_s),
                "skipped": list(self.skipped),
            },
        }

    def _worst_channel(self) -> str | None:
        c = self.consistency
        if not c.available or not (c.p_value < self.rounds[0].detection.alpha):
            return None
        return str(self.final.data.labels[c.worst_channel])


def _at_prior_bound(base: Baseline) -> tuple[str, ...]:
    """Free parameters of a fit on a bound of their prior: the data pull beyond what the model file allows, so a
    candidate's evidence is against a baseline held by its prior.

    On a bound: within 1e-6 of the prior's width, or of the parameter's scale (its nominal, or 1 for a factor)
    for a prior unbounded on that side. A lower bound at 0 is not reported: it is the physical one (no loss
    factor, no added mass), which no prior can widen.
    """
    from bayespelvis.model.scales import parameter_scale

    lo, hi = _support(base)
    th = base.theta[base.model.parameters.indices(base.names)]
    unit = np.array([parameter_scale(base.model, n)[0] for n in base.names])
    tol = 1e-6 * np.where(np.isfinite(hi - lo), hi - lo, unit)
    near = (np.isfinite(lo) & (lo != 0.0) & (th - lo <= tol)) | (np.isfinite(hi) & (hi - th <= tol))
    return tuple(n for n, b in zip(base.names, near, strict=True) if b)


def _parameter_json(r: Refit, name: str) -> dict[str, Any]:
    """An added parameter in ``--json`` (:meth:`Refit.interval`): ``interval_99_7`` its 99.73 % interval within the
    prior; ``mean, sd`` the MAP and Laplace SD (``"laplace"``), or the profile interval's centre and a third of
    its half-width, so that ``mean -+ 3 sd`` is the interval (``"profile"``). NaN is written as null."""
    iv = r.interval(name)
    return {
        "mean": _nan_none(iv.mean),
        "sd": _nan_none(iv.sd),
        "at_prior_bound": name in r.at_prior_bound,
        "map": _nan_none(iv.map),
        "laplace_sd": _nan_none(iv.laplace_sd),
        "interval_99_7": [_nan_none(iv.lower), _nan_none(iv.upper)],
        "interval_method": iv.method,
    }


def _nan_none(x: float) -> float | None:
    return None if not np.isfinite(x) else float(x)


def select_lines(data: FRFData, max_lines: int, band: tuple[float, float] | None = None) -> FRFData:
    """The lines a diagnosis uses: :meth:`FRFData.thinned` (every k-th, at most ``max_lines``) of those in
    ``band`` (Hz; the model file's ``[model] lines`` band, when it gives one)."""
    return (data if band is None else data.band(*band)).thinned(max_lines)


def _noise(model: PelvisModel, data: FRFData, settings: DiagnoseSettings) -> tuple[Consistency, float, str, float]:
    """The consistency test, the noise amplitude and its source, and the relative SD of ``g^2`` to carry.

    An estimated ``g`` comes from the lines the diagnosis does not use when there are enough of them, so that it
    is independent of the tested residuals and its standard error enters the nulls exactly; when every line is
    used, the residual's null-space part is fixed by the estimate and the nulls take ``g`` as known (the omnibus
    test is then slightly conservative).
    """
    rows = match_outputs(model, data, require_all=True)
    if model.spec.noise_kind != "receptance":  # a 0 Hz line has no receptance noise amplitude of another kind
        data = data.band(*_positive(data))
    used = np.isin(data.frequency_hz, select_lines(data, settings.max_lines, model.spec.lines.band).frequency_hz)
    rest = ~used if np.count_nonzero(~used) >= _MIN_NOISE_LINES else np.ones_like(used)
    rng = np.random.default_rng(settings.seed)
    scale = noise_line_scale(model.spec.noise_kind, data.omega)
    h = data.H if scale is None else data.H / scale  # per line: noise of one amplitude g (the model's noise kind)
    cons = consistency_test(model.output_map[rows], h, data.noise_g, rng, n_boot=300)
    if data.noise_g is not None:
        return cons, float(data.noise_g), "file", 0.0
    est = consistency_test(model.output_map[rows], h[:, rest], None, rng) if not rest.all() else cons
    if not est.available:
        raise DataError(
            "the recording carries no noise amplitude (UFF ID line 'g=') and its outputs do not over-determine the"
            " model's dofs, so the noise cannot be estimated without the misfit; give the file's g"
        )
    if not est.g_estimate > _NOISE_FREE * float(np.abs(h).max()):
        raise DataError(
            f"the recording is noise-free to the file's precision (noise estimated {est.g_estimate:.3g}"
            f" {KIND_UNITS[model.spec.noise_kind]} from the"
            " combinations no structure can excite): a misfit cannot be told from noise; give the file's g="
        )
    g2_sd = est.g2_relative_sd if not rest.all() else 0.0
    return cons, est.g_estimate, "consistency combinations", g2_sd


def _round(
    model: PelvisModel,
    data: FRFData,
    theta: NDArray[np.float64],
    names: tuple[str, ...],
    g: float,
    s: DiagnoseSettings,
    g2_sd: float = 0.0,
    bands: Bands | None = None,
) -> Round:
    base = baseline_state(model, data, theta, names, g)
    scr = screen(base, library(model))
    # the map's cells: the first round's (the model file's modes at its fit) in every later round, so that the
    # maps before and after compare cell by cell (and an extended model's modes need not exist)
    bands = modal_bands(model, theta, data.frequency_hz) if bands is None else bands
    n_cells = base.data.n_out * len(bands.labels)
    cells = cell_index(base.data.n_out, data.frequency_hz.size, bands)
    null = null_draws(base, scr, cells, n_cells, np.random.default_rng(s.seed + 1), s.n_boot, g2_sd)
    det = detect(base, scr, null, s.alpha)
    stat = np.bincount(cells, weights=0.5 * base.residual**2, minlength=n_cells)
    labels = tuple(base.data.labels)
    rmap = residual_map(labels, bands, stat, null.cell_mean, null.cell_var, s.q)
    family_p = {f: null.p_value(null.family_max[f], float(scr.statistic[scr.best_of(f)])) for f in null.family_max}
    return Round(base, scr, null, det, rmap, family_p)


def _explains(refit: Refit, data: FRFData, g: float, s: DiagnoseSettings, g2_sd: float) -> tuple[bool, Baseline]:
    """Whether the refit's misfit is back to the noise (omnibus p above alpha / 2)."""
    after = baseline_state(refit.model, data, refit.theta, refit.names, g)
    p = omnibus_p_value(after, np.random.default_rng(s.seed + 2), s.n_boot, g2_relative_sd=g2_sd)
    return p > s.alpha / 2, after


@dataclass(frozen=True)
class _NullFit:
    """The baseline model refitted from a candidate's refit with the added physics removed."""

    theta: NDArray[np.float64]
    log_prob: float
    log_likelihood: float


def _null_fit(base: Baseline, r: Refit, g: float) -> _NullFit:
    """The MAP of the baseline model started at the refit's values of its parameters (the added ones dropped)."""
    start = r.theta[r.model.parameters.indices(base.model.parameters.names)]
    post, res, full = map_fit(base.model, base.data, base.names, start, g)
    return _NullFit(full, float(res.log_prob), float(post.likelihood(res.theta)))


def _better_baseline(nulls: Sequence[_NullFit], log_prob: float) -> NDArray[np.float64] | None:
    """A baseline fit better than the current one (log posterior ``log_prob``), found from a candidate's refit with
    its effect removed (:func:`_null_fit`).

    A candidate's refit frees every parameter: when the baseline search had stopped in a worse basin, the refit
    escapes it and its Bayes factor would credit the candidate with the basin. Refitting the baseline model from the
    refit's values (the added parameters dropped) finds that basin for the baseline too.
    """
    best = max(nulls, key=lambda n: n.log_prob, default=None)
    return best.theta if best is not None and best.log_prob > log_prob + _BASIN_NATS else None


def _supported(r: Refit, null_log_likelihood: float) -> bool:
    """The tested parameter is off its prior's bounds and away from its null by the likelihood ratio.

    ``2 (log L_refit - log L_null) > chi2_k(_SUPPORT_LEVEL)``, ``k`` the added parameters, with ``L_null`` the better
    of the baseline and the baseline refitted from the refit's basin (:func:`_null_fit`), so that a basin the refit
    found is not credited to the candidate. Against the baseline alone a Bayes factor above ``LOG_BF_THRESHOLD``
    implies the ratio (uniform priors, a posterior narrower than its prior): the rule's content is the basin.
    The ratio does not depend on the parametrisation; the Laplace SD of a resonator's mass does (its mass and
    damping trade along a ridge that ends at the damping's prior bound): the 2 SD rule this replaces refused a
    resonator with ``log B = 80`` and named the loss factor instead (docs/diagnose.md).
    """
    from scipy.stats import chi2

    if r.candidate.parameter in r.at_prior_bound or r.posterior is None:
        return False
    ratio = 2.0 * (float(r.posterior.likelihood(r.map.theta)) - null_log_likelihood)
    return bool(ratio > chi2.ppf(_SUPPORT_LEVEL, max(r.n_added, 1)))


def _leading(refits: Sequence[Refit], log_bf: Callable[[Refit], float]) -> list[Refit]:
    """The ``_N_CHECKED`` refits of largest positive ``log_bf`` (the final two), the largest first."""
    return sorted((r for r in refits if log_bf(r) > 0.0), key=lambda r: -log_bf(r))[:_N_CHECKED]


def _checked(
    refits: tuple[Refit, ...], post: Posterior, res: MapResult, s: DiagnoseSettings, base: Evidence | None = None
) -> tuple[tuple[Refit, ...], Evidence | None]:
    """The two refits of largest positive Laplace ``log B`` checked by importance sampling (those not checked yet)
    against the baseline's importance-sampling evidence ``base`` (computed when None; returned too, None: not
    computed)."""
    contenders = [r for r in _leading(refits, lambda r: r.log_bayes_factor) if r.importance is None]
    if not contenders:
        return refits, base
    rng = np.random.default_rng(s.seed + 3)
    if base is None:
        try:
            base = importance_check(post, res, rng)
        except (BayespelvisError, np.linalg.LinAlgError, ValueError):  # no proposal for the baseline: Laplace alone
            return refits, None
    done = {id(r): with_importance(r, base, rng) for r in contenders}
    return tuple(done.get(id(r), r) for r in refits), base


def _nested(
    refits: tuple[Refit, ...], post: Posterior, res: MapResult, s: DiagnoseSettings
) -> tuple[tuple[Refit, ...], Evidence | None]:
    """The final two refits (largest positive Bayes factors) weighed by nested sampling against the baseline's
    nested-sampling evidence (``post``, ``res``; :func:`~bayespelvis.diagnose.select.with_nested`), and that
    evidence (None: not computed)."""
    final = _leading(refits, lambda r: r.log_bayes_factor_decision)
    if not final:
        return refits, None
    rng = np.random.default_rng(s.seed + 5)
    try:
        base = nested_log_evidence_box(post, res, rng)
    except (BayespelvisError, np.linalg.LinAlgError, ValueError):  # no box for the baseline: the other estimates
        return refits, None
    done = {id(r): with_nested(r, base, rng) for r in final}
    return tuple(done.get(id(r), r) for r in refits), base


@dataclass
class _Refits:
    """The refits of one :func:`_select`, a refit replaced when a hop or a second chance finds a better fit of it.

    ``null_ll``: per family (one refit each), the log-likelihood of the better of the baseline and the baseline
    refitted from the refit's basin (:func:`_supported`).
    """

    base: Baseline
    res: MapResult
    g: float
    seed: int
    restart: bool
    base_ev: Evidence | None
    base_log_lik: float
    refits: tuple[Refit, ...]
    null_ll: dict[str, float]
    base_nested: Evidence | None = None
    budget: _Budget | None = None

    def adopt(self, r: Refit, again: Refit) -> tuple[Refit, NDArray[np.float64] | None]:
        """``again`` in place of ``r`` when it fits better by more than ``_BASIN_NATS`` (the refit kept is returned),
        and a better baseline when one is found from it (then nothing is replaced: the round is to be run again)."""
        if not again.map.log_prob > r.map.log_prob + _BASIN_NATS:
            return r, None
        null = _null_fit(self.base, again, self.g)
        found = _restart_from(_better_baseline([null], self.res.log_prob) if self.restart else None, self.budget)
        if found is not None:
            return r, found
        if r.importance is not None and self.base_ev is not None:  # checked as the refit it replaces was
            again = with_importance(again, self.base_ev, np.random.default_rng(self.seed + 4))
        if r.nested is not None and self.base_nested is not None:
            again = with_nested(again, self.base_nested, np.random.default_rng(self.seed + 6))
        self.refits = tuple(again if x is r else x for x in self.refits)
        self.null_ll[again.candidate.family] = max(self.base_log_lik, null.log_likelihood)
        return again, None

    def short_of_its_score(self, r: Refit, scr: Screen) -> bool:
        """The refit's log-likelihood gain is ``_SHORTFALL_NATS`` short of half its sub-candidate's score statistic."""
        if r.posterior is None:
            return False
        gain = float(r.posterior.likelihood(r.map.theta)) - self.base_log_lik
        return gain < 0.5 * float(scr.statistic[_index(scr, r)]) - _SHORTFALL_NATS


def _restart_from(found: NDArray[np.float64] | None, budget: _Budget | None) -> NDArray[np.float64] | None:
    """A better baseline to run the round again from, unless the time budget is spent (then the round goes on)."""
    return None if found is None or _spent(budget, "a restart from a better baseline", whole_round=True) else found


def _index(scr: Screen, r: Refit) -> int:
    """The screen's index of the refit's sub-candidate."""
    return next(i for i, c in enumerate(scr.candidates) if c is r.candidate)


def _hop_refits(
    pool: _Refits, scr: Screen, log_z: float, hops: Callable[[Refit], NDArray[np.float64] | None]
) -> NDArray[np.float64] | None:
    """Hop the modes of the first refit whose Bayes factor passes and of every refit short of its score's gain
    (:meth:`_Refits.short_of_its_score`); a refit from a hop replaces the refit when better (:meth:`_Refits.adopt`).

    From the baseline's basin a large effect's refit can stay in a worse one (a 2.1 g sensor mass at 40 x noise:
    1.34 +- 0.04 g, 132 nats below the hopped 2.02 g; a 0.9 g one 34 nats below, and a resonator named instead;
    docs/diagnose.md). Returns a better baseline when one is found from a hopped refit (nothing is accepted then).
    """
    passing_hopped = False
    for r in sorted(pool.refits, key=lambda r: -r.log_bayes_factor_decision):
        passes = r.log_bayes_factor_decision > LOG_BF_THRESHOLD
        if not ((passes and not passing_hopped) or pool.short_of_its_score(r, scr)):
            continue
        passing_hopped |= passes
        try:
            hopped = hops(r)
        except _HOP_ERRORS:  # an extended model the hops cannot set up (its cost or modes): the refit as it is
            hopped = None
        if hopped is not None:
            _, better = pool.adopt(r, refit_candidate(pool.base, scr, _index(scr, r), log_z, start=hopped))
            if better is not None:
                return better
    return None


def _select(
    rd: Round,
    data: FRFData,
    g: float,
    s: DiagnoseSettings,
    g2_sd: float = 0.0,
    restart: bool = True,
    peak: FRFData | None = None,
    hops: Callable[[Refit], NDArray[np.float64] | None] | None = None,
    budget: _Budget | None = None,
) -> tuple[Round, Baseline | None, NDArray[np.float64] | None]:
    """Refit the leading families and accept the best supported one that explains the misfit.

    Before the verdicts, refits have their modes hopped (``hops``, :func:`_mode_hops` on the extended model;
    :func:`_hop_refits`), and they are judged by their Bayes factors after the hops.

    A refit that passes the Bayes factor and its parameter's support but leaves misfit is refitted once more from
    the extended model's own search on ``peak`` (the second of :func:`_peak_data`: the peak lines with the
    diagnosis lines; the first such refit of the round whose family has that search,
    :func:`~bayespelvis.diagnose.select.searched_start`): from the baseline's basin a refit can stay where the
    baseline had absorbed the effect (a delay at 40 x noise, the baseline's damping on its prior's bounds: 202
    nats below the refit from the truth, docs/diagnose.md). The new refit replaces the
    old one when it is better by more than ``_BASIN_NATS``, and is checked by importance sampling when that was.

    The first refit (by Bayes factor) that passes its verdict is accepted, unless a refit with fewer added
    parameters, its Bayes factor within ``_TIE_NATS``, passes too (:func:`_simpler_tie`): the data do not tell them
    apart, and the simpler physics is named.

    Returns the round (with its refits), the accepted fit's baseline, and a better baseline fit when one was
    found and ``restart`` and the time ``budget`` allow it (then nothing is accepted: the round is to be run again
    from it). A spent budget also skips the second chance.
    """
    ranked = sorted(rd.family_p, key=lambda f: (rd.family_p[f], -rd.screen.statistic[rd.screen.best_of(f)]))
    leading = [f for f in ranked if rd.family_p[f] < s.alpha / 2][: s.n_refit] or ranked[:1]
    base = rd.baseline
    post, res, _ = map_fit(base.model, base.data, base.names, base.theta, g)
    from bayespelvis.bayes.evidence import laplace_log_evidence

    log_z = laplace_log_evidence(post, res).log_z
    base_log_lik = float(post.likelihood(res.theta))
    refits = tuple(refit_family(base, rd.screen, f, log_z) for f in leading)
    nulls = [_null_fit(base, r, g) for r in refits]
    better = _restart_from(_better_baseline(nulls, res.log_prob) if restart else None, budget)
    if better is not None:
        return replace(rd, refits=refits, log_z=log_z), None, better
    null_ll = {r.candidate.family: max(base_log_lik, n.log_likelihood) for r, n in zip(refits, nulls, strict=True)}
    checked, base_ev = _checked(refits, post, res, s)
    pool = _Refits(base, res, g, s.seed, restart, base_ev, base_log_lik, checked, null_ll, budget=budget)
    better = _hop_refits(pool, rd.screen, log_z, hops) if hops is not None else None
    if better is not None:
        return replace(rd, refits=pool.refits, log_z=log_z), None, better
    if hops is not None:  # a refit a hop lifted into the leading two is checked as they were
        pool.refits, pool.base_ev = _checked(pool.refits, post, res, s, pool.base_ev)
    if s.nested:
        pool.refits, pool.base_nested = _nested(pool.refits, post, res, s)
    why: dict[str, str] = {}
    retry = peak

    def judge(x: Refit) -> tuple[str | None, Baseline | None]:
        return _verdict(x, data, g, s, g2_sd, pool.null_ll[x.candidate.family])

    for r in sorted(pool.refits, key=lambda r: -r.log_bayes_factor_decision):
        reason, after = judge(r)
        second_chance = reason == _MISFIT_LEFT and retry is not None and searched_start(base.model, r.model)
        if second_chance and _spent(budget, "a refit's second chance"):
            reason = f"{_MISFIT_LEFT}; its second chance (a refit from the peak lines) was skipped for time"
        elif second_chance:
            # its second chance: the refit from the extended model's own search on the lines about the peaks
            judged = r
            again = refit_candidate(base, rd.screen, _index(rd.screen, r), log_z, search=retry)
            r, better = pool.adopt(r, again)
            retry = None
            if better is not None:
                return replace(rd, refits=pool.refits, log_z=log_z), None, better
            if r is not judged:
                reason, after = judge(r)
        if reason is None:
            simpler = _simpler_tie(r, pool.refits, judge, why)
            if simpler is not None:
                why[r.candidate.family] = (
                    f"{simpler[0].candidate.family} adds fewer parameters and its log B is within {_TIE_NATS:g} nat"
                )
                r, after = simpler
            r, after, better = _with_intervals(pool, r, after, rd.screen, log_z, budget, judge)
            if better is not None:
                return replace(rd, refits=pool.refits, log_z=log_z), None, better
            pool.refits = tuple(r if x.candidate is r.candidate else x for x in pool.refits)
            return replace(rd, refits=pool.refits, accepted=r, log_z=log_z, rejected=why), after, None
        why[r.candidate.family] = reason
    return replace(rd, refits=pool.refits, log_z=log_z, rejected=why), None, None


def _with_intervals(
    pool: _Refits,
    r: Refit,
    after: Baseline | None,
    scr: Screen,
    log_z: float,
    budget: _Budget | None,
    judge: Callable[[Refit], tuple[str | None, Baseline | None]],
) -> tuple[Refit, Baseline | None, NDArray[np.float64] | None]:
    """The accepted refit with the intervals of its added parameters (:func:`profile_intervals`), its fit and
    verdict again from a better basin when a profile point found one (:meth:`_Refits.adopt`; once), and a better
    baseline when that refit gives one (the round is then run again).

    The profiles are optional: no profile fit starts that would end past the time budget's deadline (expected to
    take as long as the longest profile fit so far; the first, no time), nor the refit from a better point
    (``_REFIT_FITS`` of them); the Laplace intervals stand where a profile was cut. A better profile point that
    was not refitted from (time), or whose refit was not kept (not better by ``_BASIN_NATS``) or fails its verdict,
    leaves the accepted refit and its intervals (taken against the lower MAP: wider) as they were, and
    :attr:`Refit.map_below_profile_nats` says by how much its MAP is below that point.
    """

    def stop(expected_s: float = 0.0) -> bool:
        return _spent(budget, PROFILES, expected_s=expected_s)

    if stop():
        return r, after, None
    started = time.monotonic()
    try:
        grids = _held_grids(scr, r.candidate)
        prof = profile_intervals(r, pool.base.data, pool.g, stop=stop, grids=grids)
        # the refit from a better point: a fit of every parameter, its null fit and its verdict
        if prof.better is not None and not _spent(budget, _REFIT_FROM_PROFILE, expected_s=_REFIT_FITS * prof.fit_s):
            kept, better = pool.adopt(r, refit_candidate(pool.base, scr, _index(scr, r), log_z, start=prof.better))
            if better is not None:
                return r, after, better
            reason, after_kept = judge(kept) if kept is not r else (None, after)
            if kept is not r and reason is None:
                r, after = kept, after_kept
                prof = profile_intervals(r, pool.base.data, pool.g, stop=stop, grids=grids, fit_s=prof.fit_s)
        below = prof.better_log_prob - r.map.log_prob if prof.better is not None else float("nan")
        return replace(r, intervals=prof.intervals, map_below_profile_nats=below), after, None
    finally:
        if budget is not None:
            budget.aside_s += time.monotonic() - started


def _held_grids(scr: Screen, cand: SubCandidate) -> dict[str, tuple[float, ...]]:
    """The values the screen held each of the candidate's parameters at, over its sub-candidates of the same
    terms and output laws (a resonator at the same point and direction: its frequency grid), where there are
    several."""

    def physics(c: SubCandidate) -> dict[str, Any]:
        return {k: v for k, v in c.fragment.items() if k != "parameters"}

    same = [c for c in scr.candidates if c.family == cand.family and physics(c) == physics(cand)]
    out = {}
    for name in cand.fragment["parameters"]:
        values = sorted({float(c.held[name]) for c in same if name in c.held})
        if len(values) > 1:
            out[name] = tuple(values)
    return out


def _simpler_tie(
    r: Refit,
    refits: Sequence[Refit],
    judge: Callable[[Refit], tuple[str | None, Baseline | None]],
    why: dict[str, str],
) -> tuple[Refit, Baseline | None] | None:
    """A refit with fewer added parameters than the accepted ``r``, its Bayes factor within ``_TIE_NATS`` of r's,
    that passes its verdict (``judge``): the fewest added parameters first, then the largest Bayes factor.

    Refits of a family in ``why`` (judged already, and not accepted) are left out; those judged here and not
    accepted are entered in it with their reason.
    """
    ties = [
        x
        for x in refits
        if x.candidate.family not in why
        and x.n_added < r.n_added
        and x.log_bayes_factor_decision > r.log_bayes_factor_decision - _TIE_NATS
    ]
    for x in sorted(ties, key=lambda x: (x.n_added, -x.log_bayes_factor_decision)):
        reason, after = judge(x)
        if reason is None:
            return x, after
        why[x.candidate.family] = reason
    return None


def _verdict(
    r: Refit, data: FRFData, g: float, s: DiagnoseSettings, g2_sd: float, null_log_likelihood: float
) -> tuple[str | None, Baseline | None]:
    """Why the refit is not accepted (None: accepted), and its fit's state when its misfit was tested."""
    if r.log_bayes_factor_decision <= LOG_BF_THRESHOLD:
        return f"log B {r.log_bayes_factor_decision:.3g} not above the threshold {LOG_BF_THRESHOLD:.2f}", None
    if not _supported(r, null_log_likelihood):
        return _NOT_SUPPORTED, None
    ok, after = _explains(r, data, g, s, g2_sd)
    return (None if ok else _MISFIT_LEFT), after


def diagnose(
    model: PelvisModel,
    recording: FRFData,
    settings: DiagnoseSettings | None = None,
    progress: Callable[[str], None] | None = None,
) -> Diagnosis:
    """Diagnose a recording against a model (module docstring).

    Parameters
    ----------
    model : PelvisModel
    recording : FRFData
        The recorded FRFs, every output of the model (any FRF kind; converted to receptance).
    settings : DiagnoseSettings, optional
    progress : callable, optional
        Called with a short message at each step.

    Raises
    ------
    DataError
        If the recording misses an output of the model or has no usable noise level.
    """
    s = DiagnoseSettings() if settings is None else settings
    budget = _Budget(s.time_budget_s)
    say = progress or (lambda _msg: None)
    rec = recording if recording.kind == "receptance" else recording.as_kind("receptance")
    # an estimated g carries its own standard error into every null (detect.null_draws); the file's g is exact
    consistency, g, g_source, g2_sd = _noise(model, rec, s)
    data = select_lines(rec, s.max_lines, model.spec.lines.band)
    say(f"baseline fit of {model.spec.name} on {data.frequency_hz.size} lines")
    names = model.free_parameters()
    theta = _first_fit(model, data, names, s)

    peak = _peak_data(model, rec, data, g) if s.peak_search else None

    poles: list[NDArray[np.float64]] = []  # PolyMAX's poles of the recording, identified once

    def identified() -> NDArray[np.float64]:
        if not poles:
            poles.append(_identified(model, _pool(model, rec)))
        return poles[0]

    def second(at: NDArray[np.float64]) -> NDArray[np.float64] | None:
        assert peak is not None
        if _spent(budget, "the second baseline search"):
            return None
        better = _peak_fit(model, peak, data, names, g, at, say)
        if _spent(budget, "mode hops"):  # not even PolyMAX's poles for them
            return better
        start = at if better is None else better
        hopped = _mode_hops(model, _pool(model, rec), data, names, g, start, say, identified(), budget)
        return better if hopped is None else hopped

    def refit_hops(r: Refit) -> NDArray[np.float64] | None:
        if _spent(budget, "mode hops"):
            return None
        return _mode_hops(r.model, _pool(r.model, rec), data, r.names, g, r.theta, say, identified(), budget)

    hops = refit_hops if s.peak_search else None
    for attempt in range(_MAX_RESTARTS + 1):
        first = second if attempt == 0 and peak is not None else None
        run = _rounds(
            model, data, theta, names, g, s, g2_sd, say, first, None if peak is None else peak[1], hops, budget
        )
        if not run.found or attempt == _MAX_RESTARTS:
            break
        if _spent(budget, "the search for a better baseline from the final fit", whole_round=True):
            break
        better = _base_from_final(model, data, names, run, g)
        if better is None:
            break
        say(f"a better fit of {model.spec.name} found from the final fit with the added physics removed; again from it")
        theta = better
    rounds, found, current, theta, names, final = run.rounds, run.found, run.model, run.theta, run.names, run.final
    verdict = found[0] if found else ("none" if not rounds[0].detection.detected else "unexplained")
    if s.identify:
        say("identifying the recording's modes and comparing them with the model's")
    modes: dict[str, Any] = {}
    if s.identify:  # a table the fits' modes or the recording's identification cannot give does not end the run
        try:
            modes = _modes(model, rounds[0].baseline, final, rec, s.seed)
        except _HOP_ERRORS as exc:
            modes = {"error": first_line(exc)}
            say(f"no modal table: {modes['error']}")
    if rounds[-1].accepted is None:  # the last round's fit is the final one
        final_map = rounds[-1].map
    else:  # the last round added a candidate: the map of its fit, as a next round would compute it
        say("residual map of the final fit")
        final_map = _round(current, data, theta, names, g, s, g2_sd, rounds[0].map.bands).map
    if budget.skipped:
        say(f"time budget of {s.time_budget_s:g} s spent; not run: {', '.join(budget.skipped)}")
    return Diagnosis(
        consistency,
        tuple(rounds),
        verdict,
        tuple(found),
        g,
        g_source,
        data.frequency_hz.size,
        final,
        modes,
        final_map,
        s.time_budget_s,
        tuple(budget.skipped),
        time.monotonic() - budget.started,
    )


def _first_fit(model: PelvisModel, data: FRFData, names: tuple[str, ...], s: DiagnoseSettings) -> NDArray[np.float64]:
    """The baseline fit: the MAP of the model file on the diagnosis lines ``data`` (uniform priors).

    Eq. 6 with weights (1, 1) (Eq. 8 gives real and imaginary parts one variance), so that ``P r = 0``; within the
    priors' supports (:func:`_map_search`): the evidence, the scores and the refits are taken under the prior, and
    a fit outside it has no posterior mass.
    """
    return _map_search(model, data, names, 2, np.random.default_rng(s.seed))


def _map_search(
    model: PelvisModel, data: FRFData, names: tuple[str, ...], n_starts: int, rng: np.random.Generator | None = None
) -> NDArray[np.float64]:
    """The global search of Eq. 6 (weights (1, 1)) held within the priors' supports.

    The updating search runs in its own box (0.01-100 x nominal); when it ends inside the priors, that is the
    MAP. When it ends outside (at 40 x noise a damping coefficient at 2 % of its prior's lower bound, traded for
    a hysteretic factor), the better of two: its optimum clipped into the priors and polished there, and the
    search within the priors (its equation-error start and refinements). Neither alone suffices: the box can
    block the path to the optimum (a clean 40 x recording: 316 nats short within it, the optimum itself from
    outside), and the polished point can stay in a worse basin (the 4 g sensor mass of docs/diagnose.md: 43
    nats short).
    """
    from bayespelvis.update.cost import UpdateCost
    from bayespelvis.update.local import local_fit
    from bayespelvis.update.search import fit

    weights = (1.0, 1.0)
    free = fit(model, data, names, n_starts=n_starts, weights=weights, rng=rng)
    cost = UpdateCost(model, data, names, fixed=free.theta, weights=weights, within_prior=True)
    x = cost.x_of(free.theta)
    if np.all((x >= cost.lower) & (x <= cost.upper)):
        return free.theta
    polished = local_fit(cost, cost.clip(x))
    # the equation-error start and its refinements (no Latin-hypercube starts: they are the wide search's)
    boxed = fit(model, data, names, n_starts=0, weights=weights, within_prior=True)
    return polished.theta if polished.cost <= cost.cost_theta(boxed.theta) else boxed.theta


def _pool(model: PelvisModel, rec: FRFData) -> FRFData:
    """The recording's lines in the model file's band (above 0 Hz where the noise is not of receptances)."""
    pool = rec if model.spec.lines.band is None else rec.band(*model.spec.lines.band)
    return pool if model.spec.noise_kind == "receptance" else pool.band(*_positive(pool))


def _peak_data(model: PelvisModel, rec: FRFData, data: FRFData, g: float) -> tuple[FRFData, FRFData] | None:
    """The recording's lines about its resonance peaks: alone, and with the diagnosis lines ``data``.

    :func:`~bayespelvis.diagnose.baseline.peak_lines`: ``_PEAK_HALF_WIDTH`` lines on each side of at most one peak
    per dof, where the data fix each mode's frequency. None when the recording has no other lines, when no peak
    adds one, or when the model has no equation-error start (the searches that use these lines).
    """
    from bayespelvis.diagnose.baseline import peak_lines
    from bayespelvis.update.equation_error import equation_error_applicable

    pool = _pool(model, rec)
    if pool.frequency_hz.size <= data.frequency_hz.size or not equation_error_applicable(model):
        return None
    scale = noise_line_scale(model.spec.noise_kind, pool.omega)
    used = np.flatnonzero(np.isin(pool.frequency_hz, data.frequency_hz))
    idx = peak_lines(pool, model.n_dof, _PEAK_HALF_WIDTH, g if scale is None else g * scale)
    both = np.union1d(used, idx)
    return None if both.size == used.size else (pool.at_lines(idx), pool.at_lines(both))


def _peak_fit(
    model: PelvisModel,
    peak: tuple[FRFData, FRFData],
    data: FRFData,
    names: tuple[str, ...],
    g: float,
    theta: NDArray[np.float64],
    say: Callable[[str], None] | None = None,
) -> NDArray[np.float64] | None:
    """The baseline searched again on the lines about the recording's resonance peaks; None if not better.

    On every k-th line (0.95 Hz apart on a 0.05 Hz recording, wider than most half-power bands) the cost has
    basins tens of posterior SDs apart, and at high noise the equation-error start falls in a wrong one
    (docs/diagnose.md). Two searches (the equation-error start and its refinements, no Latin-hypercube starts),
    each optimum polished by a local fit on the diagnosis lines ``data``, the better kept:

    - on the peak lines alone (``peak[0]``, :func:`_peak_data`): between the every-k-th lines a sharp model mode
      reaches the recording's peak only by passing its resonance through one of them, a barrier that held the
      search with them in a wrong basin (clean 40 x recordings: the upper modes 5-10 % off, 57-176 nats short of
      the optimum, which the search on the peak lines alone reached);
    - on the peak lines and the diagnosis lines (``peak[1]``): with a physics the model lacks, its fit to the
      peaks alone can end far off on the diagnosis lines (a 4 g sensor mass at 40 x, at the defaults: 73466 nats
      worse than the first fit there; with the diagnosis lines, better).

    Returns
    -------
    (n_param,) ndarray or None
        The better of the two polished fits when its log-likelihood on the diagnosis lines beats that of
        ``theta`` by more than ``_BASIN_NATS``; None when it does not.
    """
    from bayespelvis.update.cost import UpdateCost
    from bayespelvis.update.local import local_fit
    from bayespelvis.update.search import fit

    if say is not None:
        n_peak, n_data = peak[0].frequency_hz.size, data.frequency_hz.size
        say(
            f"mismatch at the first fit: fit again on the {n_peak} lines about the resonance peaks,"
            f" alone and with the {n_data} diagnosis lines"
        )
    weights = (1.0, 1.0)
    cost = UpdateCost(model, data, names, fixed=theta, weights=weights, within_prior=True)
    first_cost = cost.cost_theta(theta)
    best, best_cost = theta, first_cost
    for lines in peak:
        # the equation-error start and its refinements only (at most 5 local fits): on the peak lines they found
        # the optimum next to the truth where two Latin-hypercube starts more added nothing (docs/diagnose.md);
        # in the updating box alone (in both boxes, as in _map_search, one such search took 278 s at the
        # defaults on 40 x noise), polished within the priors
        polished = local_fit(cost, cost.clip(cost.x_of(fit(model, lines, names, n_starts=0, weights=weights).theta)))
        if polished.cost < best_cost:
            best, best_cost = polished.theta, polished.cost
    # Eq. 6 with weights (1, 1) over the noise's power is minus the Gaussian log-likelihood (Eq. 8, g^2 / 2 per part)
    gain = (first_cost - best_cost) / (g * cost.noise_unit) ** 2
    return best if gain > _BASIN_NATS else None


def _mode_hops(
    model: PelvisModel,
    pool: FRFData,
    data: FRFData,
    names: tuple[str, ...],
    g: float,
    theta: NDArray[np.float64],
    say: Callable[[str], None] | None = None,
    identified: NDArray[np.float64] | None = None,
    budget: _Budget | None = None,
) -> NDArray[np.float64] | None:
    """Hops of the fit's modes to frequencies the recording shows (:mod:`bayespelvis.update.hops`).

    Each hop moves modes in the parameters and polishes the result by a local fit of Eq. 6 on the diagnosis lines
    ``data`` within the priors; it is kept when it beats the best so far by more than ``_BASIN_NATS``.

    - First, every mode paired with a pole PolyMAX identifies in ``pool`` (the recording's lines in the model
      file's band) to that pole (the unpaired modes free), when one of them is off by more than ``_HOP_REACH[0]``.
    - Then up to ``_MAX_HOPS`` times, at the best fit so far: the largest untried peak of the residual power
      (:func:`_residual_peaks_hz`), and a mode next to it moved onto it, every other mode held at its frequency
      (:func:`_next_move`).

    At 40 x the paper's noise, fits with sharp upper modes 1-10 % off (24-255 nats above the optimum next to the
    truth) reached it this way (docs/diagnose.md). ``identified``: the poles' frequencies when they are known
    already (:func:`_identified` of ``pool``; PolyMAX takes seconds). No move starts once the time ``budget`` is
    spent.

    Returns
    -------
    (n_param,) ndarray or None
        The best fit when it beats ``theta`` by more than ``_BASIN_NATS``; None when no hop does.
    """
    from bayespelvis.update.cost import UpdateCost
    from bayespelvis.update.hops import mode_frequencies, move_modes, pair_frequencies
    from bayespelvis.update.local import local_fit

    cost = UpdateCost(model, data, names, fixed=theta, weights=(1.0, 1.0), within_prior=True)
    nats = (g * cost.noise_unit) ** 2  # Eq. 6 with weights (1, 1) per nat (_peak_fit)
    x, c = cost.x_of(theta), cost.cost_theta(theta)
    first = c

    def hop(modes: NDArray[np.intp], target: NDArray[np.float64]) -> None:
        nonlocal x, c
        if _spent(budget, "mode hops"):
            return
        try:
            polished = local_fit(cost, move_modes(cost, x, modes, target))
        except _HOP_ERRORS:
            return
        if polished.cost < c - _BASIN_NATS * nats:
            x, c = polished.x, polished.cost

    try:
        fm = mode_frequencies(model, theta)
    except _HOP_ERRORS:
        return None
    if say is not None:
        say("hopping the fit's modes to the recording's identified poles and residual peaks")
    fid = _identified(model, pool) if identified is None else identified
    mi, ii = pair_frequencies(fm, fid, max_log_ratio=_HOP_REACH[1])
    if np.any(np.abs(np.log(fm[mi] / fid[ii])) > _HOP_REACH[0]):
        hop(mi, fid[ii])
    f_lines = pool.frequency_hz
    spacing = float(np.median(np.diff(f_lines))) if f_lines.size > 1 else 0.0
    tried: list[tuple[float, float]] = []
    for _ in range(_MAX_HOPS):
        if _spent(budget, "mode hops"):
            break
        th = cost.theta(x)
        try:
            fm = mode_frequencies(model, th)
            move = _next_move(fm, _residual_peaks_hz(model, pool, th, g), spacing, tried)
        except _HOP_ERRORS:
            break
        if move is None:
            break
        tried.append(move)
        target = fm.copy()
        target[int(np.argmin(np.abs(fm - move[0])))] = move[1]
        hop(np.arange(fm.size), target)
    return cost.theta(x) if (first - c) / nats > _BASIN_NATS else None


def _residual_peaks_hz(model: PelvisModel, pool: FRFData, theta: NDArray[np.float64], g: float) -> NDArray[np.float64]:
    """Peaks of the residual power of the fit ``theta`` over ``pool``, the largest first, Hz.

    :func:`~bayespelvis.identify.diagnostics.residual_peaks` on ``(H(theta) - D) / s_k`` with the Eq. 8 amplitude
    ``g`` (one degree of freedom per term), windows of ``2 _HOP_HALF_WINDOW + 1`` lines, a false peak anywhere in
    the band with probability ``_HOP_FALSE_PEAK``.
    """
    from bayespelvis.frf.synthesis import frf
    from bayespelvis.identify.diagnostics import residual_peaks

    rows = match_outputs(model, pool, require_all=False)
    resid = frf(model, theta, pool.omega)[rows] - pool.H
    scale = noise_line_scale(model.spec.noise_kind, pool.omega)
    if scale is not None:
        resid = resid / scale
    window = 2 * _HOP_HALF_WINDOW + 1
    f, excess, _ = residual_peaks(
        pool.frequency_hz, resid, sigma=g, window=window, p_value=_HOP_FALSE_PEAK, dof_per_term=1
    )
    return np.asarray(f[np.argsort(-excess, kind="stable")], dtype=float)


def _next_move(
    fm: NDArray[np.float64], peaks_hz: NDArray[np.float64], spacing: float, tried: list[tuple[float, float]]
) -> tuple[float, float] | None:
    """The first untried move ``(mode's frequency, peak's)`` of :func:`_mode_hops`, peaks in the order given.

    For each peak, the nearest mode below it and the nearest above (the nearer first), when it is more than
    ``_HOP_REACH[0]`` and ``_HOP_MIN_LINES`` lines from the peak and at most ``_HOP_REACH[1]``. A mode that sits
    on a peak is not moved; its neighbour on the other side may be moved onto that peak too (a pair of modes
    in one place, which the local fit then parts: at 40 x noise the move that found the optimum of ``clean_135``).
    """
    for f_peak in map(float, peaks_hz):
        near = max(_HOP_REACH[0] * f_peak, _HOP_MIN_LINES * spacing)
        below, above = fm[fm < f_peak], fm[fm >= f_peak]
        sides = ([float(below.max())] if below.size else []) + ([float(above.min())] if above.size else [])
        for f_mode in sorted(sides, key=lambda f: abs(f - f_peak)):
            done = any(abs(f_peak - p) < near and abs(f_mode - m) < near for m, p in tried)
            if not done and near < abs(f_peak - f_mode) <= _HOP_REACH[1] * f_peak:
                return f_mode, f_peak
    return None


def _identified(model: PelvisModel, rec: FRFData) -> NDArray[np.float64]:
    """Frequencies of the poles PolyMAX identifies in ``rec`` (ascending, Hz; empty when it identifies none)."""
    try:
        return np.sort(_identify(model, rec).frequency_hz)
    except _HOP_ERRORS:
        return np.zeros(0)


def _identify(model: PelvisModel, rec: FRFData) -> IdentifiedModes:
    """PolyMAX on ``rec`` in the FRF kind of the model file's noise (where it has one amplitude)."""
    from bayespelvis.identify import polymax

    kind = model.spec.noise_kind
    return polymax(rec if kind == "receptance" else rec.band(*_positive(rec)).as_kind(kind))


@dataclass(frozen=True)
class _Run:
    """The rounds of one diagnosis from one baseline fit, and where they ended."""

    rounds: list[Round]
    found: list[str]
    model: PelvisModel
    theta: NDArray[np.float64]
    names: tuple[str, ...]
    final: Baseline


def _rounds(
    model: PelvisModel,
    data: FRFData,
    theta: NDArray[np.float64],
    names: tuple[str, ...],
    g: float,
    s: DiagnoseSettings,
    g2_sd: float,
    say: Callable[[str], None],
    second: Callable[[NDArray[np.float64]], NDArray[np.float64] | None] | None = None,
    peak: FRFData | None = None,
    hops: Callable[[Refit], NDArray[np.float64] | None] | None = None,
    budget: _Budget | None = None,
) -> _Run:
    """Screen-detect-select rounds from the baseline fit ``theta`` until nothing is detected or accepted.

    ``second`` is the baseline's second search (:func:`_peak_fit`, then :func:`_mode_hops`): run once, when the
    first round detects a mismatch, before any candidate is refitted; when it finds a better fit the round is run
    again from it.
    ``peak`` holds the lines of a refit's second chance and ``hops`` the refits' mode hops (:func:`_select`).
    Once the time ``budget`` is spent no round after the first refits its candidates (its misfit remains; the last
    accepted fit is the final one).
    """
    rounds: list[Round] = []
    found: list[str] = []
    current, final = model, None
    restarts = 0
    k = 0
    while k < s.max_rounds:
        started = time.monotonic()
        say(f"round {k + 1}: screening candidates and simulating the null")
        rd = _round(current, data, theta, names, g, s, g2_sd, rounds[0].map.bands if rounds else None)
        if not rd.detection.detected:
            rounds.append(rd)
            final = rd.baseline
            break
        if rounds and _spent(budget, SKIPPED_LATER_REFITS, whole_round=True):
            rounds.append(rd)  # its misfit is reported as remaining
            final = rd.baseline  # the last accepted model's fit (at a better basin when a restart found one)
            break
        if second is not None and not rounds:
            better_fit, second = second(theta), None
            if better_fit is not None:
                say(f"round 1: a better fit of {current.spec.name} found with the peak lines; testing again from it")
                theta = better_fit
                continue
        say(f"round {k + 1}: mismatch detected (p = {rd.detection.p_value:.3g}); refitting the leading candidates")
        restart = restarts < _MAX_RESTARTS
        aside = 0.0 if budget is None else budget.aside_s
        rd, after, better = _select(rd, data, g, s, g2_sd, restart=restart, peak=peak, hops=hops, budget=budget)
        if budget is not None:  # a round's length without its profiles (a later round need not take them)
            budget.round_s = max(budget.round_s, time.monotonic() - started - (budget.aside_s - aside))
        if better is not None:  # the fit had stopped in a worse basin: test again
            say(f"round {k + 1}: a better fit of {current.spec.name} found from a refit; testing again from it")
            theta, restarts = better, restarts + 1
            continue
        k += 1
        rounds.append(rd)
        if rd.accepted is None:
            final = rd.baseline
            break
        found.append(rd.accepted.candidate.family)
        current, theta, names, final = rd.accepted.model, rd.accepted.theta, rd.accepted.names, after
    assert final is not None
    return _Run(rounds, found, current, theta, names, final)


def _base_from_final(
    model: PelvisModel, data: FRFData, names: tuple[str, ...], run: _Run, g: float
) -> NDArray[np.float64] | None:
    """The model file's own fit started from the final fit with the added physics removed, if it is better.

    A later round can find a better basin of the extended model (its own refits, :func:`_better_baseline`); the
    first round's verdict was made at the first baseline. When the model file's fit from that basin beats the
    first baseline by more than ``_BASIN_NATS``, the first baseline was stuck and the diagnosis starts again.
    """
    first = run.rounds[0].baseline
    start = run.theta[run.model.parameters.indices(model.parameters.names)]
    _, res, full = map_fit(model, data, names, start, g)
    _, res0, _ = map_fit(model, data, names, first.theta, g)
    return full if res.log_prob > res0.log_prob + _BASIN_NATS else None


def _model_modes(
    base: Baseline, theta: NDArray[np.float64] | None = None
) -> tuple[NDArray[np.complex128], NDArray[np.complex128]]:
    from bayespelvis.modal.exact import exact_poles
    from bayespelvis.modal.fixed_point import fixed_point_modes

    th = base.theta if theta is None else theta
    if base.model.polynomial:
        ex = exact_poles(base.model, th)
        return ex.upper, ex.residues[base.rows][:, : ex.n_modes]
    fp = fixed_point_modes(base.model, th)
    return fp.poles, fp.shapes_out[base.rows]


def _mode_sd(base: Baseline, n_modes: int, rng: np.random.Generator) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """SD of each mode's frequency (Hz) and damping ratio over draws of the fit's Gaussian (Laplace) approximation.

    The free parameters are drawn from ``N(theta_hat, (J^T J)^-1)`` (:attr:`Baseline.covariance`), truncated to
    the prior's support (a loss factor at 0 has no negative draws), and each draw's
    modes computed as at the fit (exact poles, or the fixed point, Eqs. 9-15), paired with the fit's by frequency
    order. NaN where the covariance is not available or fewer than half of the draws gave every mode.
    """
    nan = np.full(n_modes, np.nan)
    if base.covariance is None:
        return nan, nan
    idx = base.model.parameters.indices(base.names)
    w, v = np.linalg.eigh(0.5 * (base.covariance + base.covariance.T))
    root = v * np.sqrt(np.maximum(w, 0.0))
    freqs, damps = [], []
    lo, hi = _support(base)
    for z in rng.standard_normal((_MODE_DRAWS, len(idx))):
        th = base.theta.copy()
        th[idx] += root @ z
        if np.any(th[idx] < lo) or np.any(th[idx] > hi):  # outside the prior's support: no structure
            continue
        try:
            poles, _ = _model_modes(base, th)
        except (BayespelvisError, np.linalg.LinAlgError, ValueError, FloatingPointError):
            continue
        if poles.size != n_modes or not np.all(np.isfinite(poles)):
            continue
        freqs.append(np.abs(poles) / (2 * np.pi))
        damps.append(-poles.real / np.abs(poles))
    if len(freqs) < _MODE_DRAWS // 2:
        return nan, nan
    return np.std(freqs, axis=0, ddof=1), np.std(damps, axis=0, ddof=1)


def _support(base: Baseline) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Lower and upper bounds of the free parameters' priors (SI)."""
    from bayespelvis.bayes.priors import model_prior

    prior = model_prior(base.model, base.names)
    return prior.lower, prior.upper


def _positive(data: FRFData) -> tuple[float, float]:
    """The band of ``data``'s lines above 0 Hz."""
    f = data.frequency_hz
    return float(f[f > 0][0]), float(f[-1])


def _modes(model: PelvisModel, before: Baseline, after: Baseline, rec: FRFData, seed: int = 0) -> dict[str, Any]:
    """Per mode: the model's frequency and damping (with their SDs, :func:`_mode_sd`) before and after against
    the identified ones, with MAC."""
    from bayespelvis.identify.evaluation import Truth, compare

    # identified where the noise has one amplitude, the file's g (MAC and poles do not depend on the kind)
    ident = _identify(model, rec)
    out: dict[str, Any] = {"identified": int(ident.frequency_hz.size), "before": [], "after": []}
    for key, base in (("before", before), ("after", after)):
        poles, shapes = _model_modes(base)
        cmp = compare(ident, Truth(key, poles, shapes))
        fr = np.abs(poles) / (2 * np.pi)
        z = -poles.real / np.abs(poles)
        fr_sd, z_sd = _mode_sd(base, poles.size, np.random.default_rng(seed))
        for r in range(poles.size):
            out[key].append(
                {
                    "mode": r + 1,
                    "model_frequency_hz": float(fr[r]),
                    "model_frequency_sd_hz": _nan_none(float(fr_sd[r])),
                    "model_damping_ratio": float(z[r]),
                    "model_damping_ratio_sd": _nan_none(float(z_sd[r])),
                    "frequency_model_minus_identified_pct": _nan_none(-float(cmp.frequency_error_pct[r])),
                    "damping_model_minus_identified_pct": _nan_none(-float(cmp.damping_error_pct[r])),
                    "mac": _nan_none(float(cmp.mac[r])),
                }
            )
    return out
