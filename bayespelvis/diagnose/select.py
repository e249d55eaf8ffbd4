"""Which physics: refit the leading candidates, weigh them by evidence, keep one only if it explains the misfit.

For each leading family (smallest family-wise score p-value first), the
extended model (the base model file plus the family's best sub-candidate, its
held parameters freed) is fitted by its MAP inside the prior box, starting from
the baseline fit and the one-step estimate of the tested parameter, and its
Laplace evidence is compared with the baseline's (:mod:`bayespelvis.bayes.evidence`):
``log B = log Z_candidate - log Z_baseline``.

A candidate is accepted when

* ``log B > LOG_BF_THRESHOLD`` (``log 20 = 3.0``, "strong" on the Kass-Raftery
  scale); a candidate's Occam factor is its posterior width over its prior
  width, so doubling the prior width of its ``k`` added parameters (uniform
  priors) lowers ``log B`` by ``k log 2`` (reported as ``log_bayes_factor_2x``);
* its refit passes the omnibus test again (the misfit is back to the noise:
  p-value above ``alpha / 2``), so that a candidate is never named because it
  absorbed part of a misfit it does not explain.

The Laplace evidences are checked by importance sampling
(:func:`importance_check`: a Student-t proposal about the Laplace Gaussian,
:func:`bayespelvis.bayes.evidence.importance_log_evidence`); where both
estimates of a Bayes factor are reliable (relative ESS of the weights at least
``MIN_RELATIVE_ESS``) the decision takes the importance-sampling one.

When no candidate passes, the verdict is ``"unexplained"``.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace

import numpy as np
from numpy.typing import NDArray

from bayespelvis.bayes.evidence import (
    EDGE_MASS_LIMIT,
    Evidence,
    importance_log_evidence,
    laplace_log_evidence,
    nested_log_evidence_box,
)
from bayespelvis.bayes.likelihood import FRFLikelihood
from bayespelvis.bayes.posterior import MapResult, Posterior, find_map
from bayespelvis.diagnose.baseline import Baseline
from bayespelvis.diagnose.candidates import SubCandidate
from bayespelvis.diagnose.screen import Screen, extended_model, extended_theta
from bayespelvis.errors import BayespelvisError, ParameterError
from bayespelvis.frf.data import FRFData
from bayespelvis.model.assembly import PelvisModel

__all__ = [
    "INTERVAL_SD",
    "LOG_BF_THRESHOLD",
    "MIN_RELATIVE_ESS",
    "ParameterInterval",
    "Refit",
    "importance_check",
    "map_fit",
    "refit_candidate",
    "refit_family",
    "searched_start",
    "with_importance",
    "with_nested",
]

#: Added law or output-law parameters up to which a refit also starts from the extended model's global search
#: (a resonator's three would make its equation-error profile five-dimensional: minutes instead of seconds).
_MAX_PROFILED = 1
#: Fractions of the one-step estimate's step from the null from which a refit may also start.
_BACKTRACK = (0.5, 0.25)
#: Bayes-factor threshold of acceptance, natural log (20:1, "strong").
LOG_BF_THRESHOLD = float(np.log(20.0))
#: Relative ESS of the importance weights above which the importance-sampling evidence is taken as reliable.
MIN_RELATIVE_ESS = 0.1
#: Draws of the importance-sampling check (per model).
N_IMPORTANCE = 2000
#: Sub-candidates with distinct held values (a resonator's frequency, a power law's exponent) refitted per family:
#: 1 by default, the one of largest score. 3 named a 21 g resonator at 40 x noise that 1 did not (docs/diagnose.md),
#: but with them a 4 g sensor mass at 40 x took 10 min 33 s at the CLI defaults, over the 10 minutes allowed.
N_HELD_REFITS = 1


#: Half-width of an added parameter's interval in SD equivalents: 3, 99.73 % (the likelihood-ratio interval of
#: ``chi2_1 = 9`` for a profile, :mod:`bayespelvis.diagnose.profile`).
INTERVAL_SD = 3.0


@dataclass(frozen=True)
class ParameterInterval:
    """An added parameter's estimate and interval (SI units).

    Attributes
    ----------
    map, laplace_sd : float
        The MAP and the Laplace SD.
    lower, upper : float
        The interval: ``map -+ INTERVAL_SD laplace_sd`` within the prior (``method="laplace"``), or the profile
        of the log posterior's ``INTERVAL_SD^2 / 2``-nat drop (``"profile"``, :mod:`bayespelvis.diagnose.profile`).
    method : str
    """

    map: float
    laplace_sd: float
    lower: float
    upper: float
    method: str = "laplace"

    @classmethod
    def laplace(cls, m: float, sd: float, bounds: tuple[float, float]) -> ParameterInterval:
        """The Laplace interval.

        Parameters
        ----------
        m, sd : float
            MAP and Laplace SD (SI).
        bounds : (float, float)
            The prior's support.

        Returns
        -------
        ParameterInterval
            ``m -+ INTERVAL_SD sd`` cut to ``bounds`` (NaN ends where ``sd`` is not finite).
        """
        if not np.isfinite(sd):
            return cls(m, sd, float("nan"), float("nan"), "laplace")
        return cls(m, sd, max(m - INTERVAL_SD * sd, bounds[0]), min(m + INTERVAL_SD * sd, bounds[1]), "laplace")

    @property
    def mean(self) -> float:
        """The estimate reported: the MAP (Laplace), the interval's centre (profile)."""
        return self.map if self.method == "laplace" else 0.5 * (self.lower + self.upper)

    @property
    def sd(self) -> float:
        """The SD reported: the Laplace SD, or the profile interval's half-width over ``INTERVAL_SD``, so that
        ``mean -+ INTERVAL_SD sd`` is the interval."""
        return self.laplace_sd if self.method == "laplace" else (self.upper - self.lower) / (2 * INTERVAL_SD)


@dataclass(frozen=True)
class Refit:
    """A candidate fitted to the data.

    Attributes
    ----------
    candidate : SubCandidate
    model : PelvisModel
        The extended model.
    names : tuple of str
        Its free parameters.
    map : MapResult
    theta : (n_param,) ndarray
        Full parameter vector of the extended model at the MAP (SI).
    log_z : float
        Laplace log-evidence.
    log_bayes_factor : float
        Against the baseline.
    added : dict of str to (float, float)
        Mean (the MAP) and Laplace SD of each added parameter, SI units.
    n_added : int
    log_bayes_factor_savage_dickey : float
        The Savage-Dickey check of ``log B``: ``log p(psi_0 | M) - log p(psi_0 | D, M)``, the prior over the
        Laplace-marginal posterior density of the tested parameter at its null (the baseline is the candidate
        at ``psi_0``, and the other priors are the baseline's), a Gaussian truncated to the prior's support.
    at_prior_bound : tuple of str
        Added parameters whose MAP sits on a bound of their prior (their Laplace SD is then no interval).
    posterior : Posterior
        The extended model's posterior (on the diagnosis lines).
    importance : Evidence or None
        The importance-sampling check of ``log_z`` (:func:`with_importance`; None: not checked).
    log_bayes_factor_importance : float
        ``log B`` by importance sampling (NaN: not checked).
    importance_reliable : bool
        Both importance-sampling evidences had a relative ESS of at least ``MIN_RELATIVE_ESS``: the decision
        takes ``log_bayes_factor_importance`` (unless nested sampling was run).
    nested : Evidence or None
        Nested sampling in a box about the MAP (:func:`with_nested`; None: not run).
    log_bayes_factor_nested : float
        ``log B`` by nested sampling, the baseline's evidence by nested sampling too (NaN: not run, or either
        box held too little of its posterior): the decision takes it when it is there.
    intervals : dict of str to ParameterInterval
        The added parameters' intervals where they were taken (:func:`bayespelvis.diagnose.profile.profile_intervals`,
        for the accepted refit; empty: the Laplace ``added``).
    map_below_profile_nats : float
        How far (nats) the MAP lies below a profile point that the refit was not moved to (NaN: none was found,
        or the refit from it is this one).
    """

    candidate: SubCandidate
    model: PelvisModel
    names: tuple[str, ...]
    map: MapResult
    theta: NDArray[np.float64]
    log_z: float
    log_bayes_factor: float
    added: dict[str, tuple[float, float]] = field(default_factory=dict)
    n_added: int = 0
    log_bayes_factor_savage_dickey: float = float("nan")
    at_prior_bound: tuple[str, ...] = ()
    posterior: Posterior | None = None
    importance: Evidence | None = None
    log_bayes_factor_importance: float = float("nan")
    importance_reliable: bool = False
    nested: Evidence | None = None
    log_bayes_factor_nested: float = float("nan")
    intervals: dict[str, ParameterInterval] = field(default_factory=dict)
    map_below_profile_nats: float = float("nan")

    @property
    def log_bayes_factor_decision(self) -> float:
        """The Bayes factor the decision takes: nested sampling where it ran, importance sampling where it was
        checked reliable, else Laplace."""
        if np.isfinite(self.log_bayes_factor_nested):
            return self.log_bayes_factor_nested
        return self.log_bayes_factor_importance if self.importance_reliable else self.log_bayes_factor

    def interval(self, name: str) -> ParameterInterval:
        """An added parameter's interval.

        Parameters
        ----------
        name : str
            One of :attr:`added`.

        Returns
        -------
        ParameterInterval
            The one taken (:attr:`intervals`), else :meth:`ParameterInterval.laplace` within the prior.
        """
        if name in self.intervals:
            return self.intervals[name]
        return ParameterInterval.laplace(*self.added[name], self.bounds(name))

    def bounds(self, name: str) -> tuple[float, float]:
        """The support of a free parameter's prior (SI; unbounded where the refit holds no posterior)."""
        if self.posterior is None or self.posterior.prior is None or name not in self.names:
            return (-np.inf, np.inf)
        i = self.names.index(name)
        return (float(self.posterior.prior.lower[i]), float(self.posterior.prior.upper[i]))

    @property
    def log_bayes_factor_2x(self) -> float:
        """``log B`` with the prior width of every added parameter doubled (uniform priors: ``- k log 2``)."""
        return self.log_bayes_factor - self.n_added * float(np.log(2.0))


def _clip_into(post: Posterior, theta: NDArray[np.float64]) -> NDArray[np.float64]:
    assert post.prior is not None
    lo, hi = post.prior.lower, post.prior.upper
    span = np.where(np.isfinite(hi - lo), hi - lo, np.abs(theta) + 1.0)
    return np.asarray(np.clip(theta, lo + 1e-6 * span, hi - 1e-6 * span))


def map_fit(
    model: PelvisModel, data: FRFData, names: tuple[str, ...], theta: NDArray[np.float64], g: float
) -> tuple[Posterior, MapResult, NDArray[np.float64]]:
    """MAP of ``names`` from ``theta`` (full vector, clipped into the prior), the Gaussian likelihood with ``g``.

    Returns the posterior, the MAP and the full parameter vector at the MAP.
    """
    lik = FRFLikelihood(model, data, names, fixed=theta, g=g, require_all_outputs=False)
    post = Posterior(lik)
    idx = model.parameters.indices(names)
    res = find_map(post, _clip_into(post, theta[idx]), max_nfev=400)
    full = theta.copy()
    full[idx] = res.theta
    return post, res, full


def refit_candidate(
    base: Baseline,
    scr: Screen,
    index: int,
    base_log_z: float,
    search: FRFData | None = None,
    start: NDArray[np.float64] | None = None,
) -> Refit:
    """Fit sub-candidate ``index`` of the screen (its held parameters freed) and weigh it against the baseline.

    ``search``: lines on which the extended model's own search runs, and from whose optimum alone the refit then
    starts (a second chance; default: the best of every start, that search on the baseline's lines; the fit
    itself is always on the baseline's lines). ``start``: the extended model's full vector to start from instead
    (a refit's modes hopped, ``workflows.diagnose``).
    """
    cand: SubCandidate = scr.candidates[index]
    model = extended_model(base.model, cand)
    added = tuple(n for n in model.parameters.names if n not in base.model.parameters.names)
    names = (*base.names, *added)
    if start is None:
        start = _start(base, scr, index, model, names, search)
    post, res, full = map_fit(model, base.data, names, start, base.g)
    try:
        log_z = laplace_log_evidence(post, res).log_z
    except ParameterError:  # a degenerate posterior (an added parameter with no information): no evidence for it
        log_z = -np.inf
    sd = res.sd * post.scale  # physical units
    info = {n: (float(full[model.parameters.index(n)]), float(sd[names.index(n)])) for n in added}
    assert post.prior is not None
    lo, hi = post.prior.lower, post.prior.upper
    scale = np.where(np.isfinite(hi - lo), hi - lo, np.abs(res.theta) + post.scale)
    near = (np.isfinite(lo) & (res.theta - lo <= 1e-6 * scale)) | (np.isfinite(hi) & (hi - res.theta <= 1e-6 * scale))
    at_bound = tuple(n for n in added if near[names.index(n)])
    sd_check = _savage_dickey(post, res, names.index(cand.parameter), cand.null_value)
    return Refit(
        cand,
        model,
        names,
        res,
        full,
        float(log_z),
        float(log_z - base_log_z),
        info,
        len(added),
        sd_check,
        at_bound,
        post,
    )


def refit_family(base: Baseline, scr: Screen, family: str, base_log_z: float, n_held: int = N_HELD_REFITS) -> Refit:
    """The best refit (by log posterior) of the family's sub-candidates of largest score with distinct held values.

    A family screened on a grid of held values (a resonator's frequency, a power law's exponent) has a multimodal
    refit: at 40 x noise a 21 g resonator at 121 Hz, refitted from its best-scoring sub-candidate (59.7 Hz), ended
    at 55.9 Hz with ``log B = 132``, and a sensor mass (``log B = 282``) was named instead; from 246 Hz its refit
    reached ``log B = 406`` (docs/diagnose.md). Up to ``n_held`` sub-candidates are refitted, each the best-scoring
    of its held values; a family without held values has one.
    """
    idx = [i for i, c in enumerate(scr.candidates) if c.family == family]
    order = sorted(idx, key=lambda i: -scr.statistic[i])
    chosen: dict[tuple[tuple[str, float], ...], int] = {}
    for i in order:
        c = scr.candidates[i]
        key = tuple(sorted((k, v) for k, v in c.held.items() if k in c.fragment["parameters"]))
        chosen.setdefault(key, i)
        if len(chosen) == n_held:
            break
    refits = [refit_candidate(base, scr, i, base_log_z) for i in chosen.values()]
    return max(refits, key=lambda r: r.map.log_prob)


def importance_check(post: Posterior, res: MapResult, rng: np.random.Generator, n: int = N_IMPORTANCE) -> Evidence:
    """Importance-sampling evidence with a Student-t proposal about the Laplace Gaussian of ``res``.

    Parameters
    ----------
    post : Posterior
    res : MapResult
        The MAP and its Laplace covariance (scaled coordinates).
    rng : numpy.random.Generator
    n : int
        Proposal draws.

    Returns
    -------
    Evidence
        ``method="importance"``; ``diagnostic`` is the relative ESS of the weights.
    """
    cov = 0.5 * (res.covariance + res.covariance.T)
    x = rng.multivariate_normal(res.x, cov, size=max(4 * post.ndim, 200), method="eigh")
    return importance_log_evidence(post, x * post.scale, rng, n=n)


def with_importance(refit: Refit, base: Evidence, rng: np.random.Generator) -> Refit:
    """``refit`` with its importance-sampling evidence, its Bayes factor by it, and whether both are reliable."""
    if refit.posterior is None:
        return refit
    try:
        ev = importance_check(refit.posterior, refit.map, rng)
    except (BayespelvisError, np.linalg.LinAlgError, ValueError):
        return refit
    lbf = float(ev.log_z - base.log_z) if np.isfinite(ev.log_z + base.log_z) else float("nan")
    reliable = bool(min(ev.diagnostic, base.diagnostic) >= MIN_RELATIVE_ESS and np.isfinite(lbf))
    return replace(refit, importance=ev, log_bayes_factor_importance=lbf, importance_reliable=reliable)


def with_nested(refit: Refit, base: Evidence, rng: np.random.Generator) -> Refit:
    """``refit`` with its nested-sampling evidence (:func:`~bayespelvis.bayes.evidence.nested_log_evidence_box`)
    and its Bayes factor by it against the baseline's ``base``.

    The Bayes factor is NaN (the decision keeps the other estimates) when either box held too little of its
    posterior (``edge_mass`` above ``EDGE_MASS_LIMIT`` after the widenings).
    """
    if refit.posterior is None:
        return refit
    try:
        ev = nested_log_evidence_box(refit.posterior, refit.map, rng)
    except (BayespelvisError, np.linalg.LinAlgError, ValueError):
        return refit
    held = bool(ev.edge_mass <= EDGE_MASS_LIMIT and base.edge_mass <= EDGE_MASS_LIMIT)  # NaN, inf: not held
    lbf = float(ev.log_z - base.log_z) if held and np.isfinite(ev.log_z + base.log_z) else float("nan")
    return replace(refit, nested=ev, log_bayes_factor_nested=lbf)


def _start(
    base: Baseline,
    scr: Screen,
    index: int,
    model: PelvisModel,
    names: tuple[str, ...],
    search: FRFData | None = None,
) -> NDArray[np.float64]:
    """The best (by log posterior) of the starts: the baseline with the one-step estimate, with half and a quarter of
    its step, the baseline itself (the candidate at its null), and the extended model's own global search (its
    equation-error start solves a mass or a stiffness linearly: when the baseline absorbed the missing physics,
    e.g. a frequency law beyond its prior, the one-step start is far from the optimum). With ``search`` (a
    refit's second chance, the other starts already tried) the search runs on those lines and is the start.
    """
    from bayespelvis.update.search import fit

    starts = _one_step_starts(base, scr, index, model)
    one_step = starts[0]
    if searched_start(base.model, model):
        try:
            own = fit(
                model,
                base.data if search is None else search,
                names,
                n_starts=0,
                rng=np.random.default_rng(0),
                fixed=one_step,
                weights=(1.0, 1.0),
                within_prior=True,
            ).theta
        except BayespelvisError:  # no equation-error start for this model: the one-step starts alone
            pass
        else:
            if search is not None:  # a second chance: the other starts were tried by the first refit
                return own
            starts.append(own)
    lik = FRFLikelihood(model, base.data, names, fixed=one_step, g=base.g, require_all_outputs=False)
    post = Posterior(lik)
    idx = model.parameters.indices(names)
    scores = [float(post.log_prob(post.to_x(_clip_into(post, t[idx])))) for t in starts]
    return starts[int(np.argmax(scores))]


def searched_start(base: PelvisModel, model: PelvisModel) -> bool:
    """Whether a refit of ``model`` (``base`` extended) also starts from the extended model's own search: at most
    ``_MAX_PROFILED`` added parameters outside the matrices (each multiplies the equation error's profile grid)."""
    in_matrices = {p for m in model.matrices for p in m.parameters}
    profiled = [n for n in model.parameters.names if n not in base.parameters.names and n not in in_matrices]
    return len(profiled) <= _MAX_PROFILED


def _one_step_starts(base: Baseline, scr: Screen, index: int, model: PelvisModel) -> list[NDArray[np.float64]]:
    """The baseline extended by sub-candidate ``index`` at its one-step estimate, at ``_BACKTRACK`` fractions of
    that step, and at its null (full vectors of ``model``, the one-step one first).

    A linearisation can overshoot far from the fit: a power law's refit from its one-step estimate ended 78510
    nats below the baseline it contains (docs/diagnose.md); the null start is never worse than the baseline.
    """
    cand = scr.candidates[index]
    null = extended_theta(model, base.theta, base.model, cand)
    i = model.parameters.index(cand.parameter)
    starts = []
    for shrink in (1.0, *_BACKTRACK):
        t = null.copy()
        t[i] = cand.null_value + shrink * (scr.psi_one_step[index] - cand.null_value)
        starts.append(t)
    return [*starts, null]


def _savage_dickey(post: Posterior, res: MapResult, i: int, null: float) -> float:
    """``log p(psi_0) - log p(psi_0 | D)`` with the Laplace marginal truncated to the prior's support."""
    from scipy import stats

    assert post.prior is not None
    lo, hi = float(post.prior.lower[i]), float(post.prior.upper[i])
    mean, sd = float(res.theta[i]), float(res.sd[i] * post.scale[i])
    if not sd > 0:
        return float("nan")
    mass = stats.norm.cdf(hi, mean, sd) - stats.norm.cdf(lo, mean, sd)
    log_post = stats.norm.logpdf(null, mean, sd) - np.log(max(mass, 1e-300))
    return float(_log_density_at(post, i, null) - log_post)


def _log_density_at(post: Posterior, i: int, value: float) -> float:
    """Log prior density of parameter ``i`` alone at ``value`` (its factor of the independent prior)."""
    assert post.prior is not None
    p = post.prior
    sub = type(p)((p.names[i],), (p.kinds[i],), p.a[i : i + 1], p.b[i : i + 1], p.lower[i : i + 1], p.upper[i : i + 1])
    return float(sub.log_pdf(np.array([value])))
