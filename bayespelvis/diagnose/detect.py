"""Is there a mismatch at all: the omnibus test and the family-wise null of the score tests, by bootstrap.

Under Eq. 8 noise ``|e|^2 / g^2 = n_n^2`` is chi-square with **one** degree of
freedom per complex residual (the modulus is half-normal, the phase uniform),
not two as for a circular complex Gaussian; its variance is twice the
Gaussian one. The omnibus statistic ``||r||^2`` (whitened,
:mod:`bayespelvis.diagnose.baseline`) therefore takes its null from a
parametric bootstrap of Eq. 8 noise at the fit, linearised: a draw ``e`` moves
the fitted residual by ``(I - P) e``, so ``S_b = ||(I - P) e_b||^2`` without a
refit per draw (the nonlinear refit differs at second order in the noise,
~1e-6 of the fit here). The same draws give, per draw, every candidate's score
statistic and every map cell's sum, so that the largest score of each family
(grids of frequencies, channels), the min-p over the families, and the cells'
null moments are calibrated together with the correlations between them.

Families share the score test's level (min-p over families). The
largest score over all sub-candidates would hand the level to the family with
the most of them (the resonator's 378 grid points and the 28 gains raised the
critical ``z`` of a family with one sub-candidate from ~2.7 to ~4.3). Instead each
family's largest statistic ``T_f`` is turned into a tail probability
``P_f(T_f) = 1 - F_1(T_f)^m_f``: ``F_1`` the null distribution function of one
sub-candidate's statistic (``chi^2_1``, or the ``chi-bar^2`` mixture
``(1 + F_chi2_1) / 2`` when every sub-candidate of the family is one-sided), and
``m_f`` the effective number of independent sub-candidates that matches the
bootstrap's 99 % quantile of ``T_f`` (1 for one sub-candidate, fewer than the grid's
points when they are correlated). The scores' statistic is ``min_f P_f(T_f)``, its
null the same minimum per bootstrap draw (Westfall-Young min-p): exact under
the bootstrap whatever the quality of the smooth tails, which only balance
the families -- roughly: a grid's effective count grows further out in the tail
(and a statistic with a heavier tail than chi-square, a gain on one channel, has
an effective count above its number of sub-candidates), so the grids get
somewhat more than an equal share and the single-parameter families somewhat less.

Decision (stated false-alarm rate ``alpha``, default 1 %): a mismatch is
detected when the omnibus p-value or the min-p over the families' scores is
below ``alpha / 2`` (Bonferroni over the two), so a recording the model
explains is called clean with probability at least ``1 - alpha``.

When ``g`` is estimated (the consistency combinations, not the file), every
statistic is divided by ``g_hat^2``: each draw's statistics are divided by a
draw ``u = g_hat^2 / g^2 ~ N(1, g2_relative_sd^2)`` (the estimate is a mean
over ~1e5 combinations: normal), so the null carries the noise level's own
uncertainty (``g2_relative_sd``; 0 for a known ``g``).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray
from scipy.stats import chi2

from bayespelvis.diagnose.baseline import Baseline, whiten
from bayespelvis.diagnose.screen import Screen
from bayespelvis.frf.noise import eq8_noise

__all__ = [
    "DEFAULT_ALPHA",
    "Detection",
    "NullDraws",
    "detect",
    "min_p",
    "null_draws",
    "omnibus_p_value",
    "residual_draws",
]

#: Stated false-alarm rate of the detection.
DEFAULT_ALPHA = 0.01
_CHUNK = 25
#: Quantile of a family's bootstrap maximum that fixes its effective number of sub-candidates: near the tail the
#: decision is made in (a grid's effective count grows out in the tail), with 10 of the default 1000 draws above it.
_TAIL_QUANTILE = 0.99


@dataclass(frozen=True)
class NullDraws:
    """Statistics of ``n_boot`` bootstrap draws of Eq. 8 noise at the fit.

    Attributes
    ----------
    omnibus : (n_boot,) ndarray
        ``||(I - P) e||^2``.
    family_max : dict of str to (n_boot,) ndarray
        Largest score statistic of each family.
    overall_max : (n_boot,) ndarray
        Largest score statistic over every sub-candidate.
    cell_mean, cell_var : (n_cells,) ndarray
        Null moments of each map cell's ``sum |e|^2 / g^2``.
    family_one_sided : dict of str to bool
        Every sub-candidate of the family is one-sided (module docstring).
    """

    omnibus: NDArray[np.float64]
    family_max: dict[str, NDArray[np.float64]]
    overall_max: NDArray[np.float64]
    cell_mean: NDArray[np.float64]
    cell_var: NDArray[np.float64]
    family_one_sided: dict[str, bool] = field(default_factory=dict)

    def p_value(self, null: NDArray[np.float64], observed: float) -> float:
        """``(1 + #{null >= observed}) / (n + 1)``."""
        return float((1 + np.sum(null >= observed)) / (null.size + 1))

    def effective_count(self, family: str) -> float:
        """``m_f``: ``F_1(q)^m_f = 0.99`` at the bootstrap's 99 % quantile ``q`` of the family's maximum."""
        q = float(np.quantile(self.family_max[family], _TAIL_QUANTILE))
        sf = float(self._sf1(family, q))
        return float(np.log(_TAIL_QUANTILE) / np.log1p(-sf)) if 0.0 < sf < 1.0 else 1.0

    def tail(self, family: str, t: float | NDArray[np.float64]) -> NDArray[np.float64]:
        """``P_f(T) = 1 - F_1(T)^m_f`` (module docstring), for one value or an array."""
        m = self.effective_count(family)
        with np.errstate(divide="ignore"):  # T = 0 of a one-sided statistic: F_1 = 0, P = 1
            return np.asarray(-np.expm1(m * np.log1p(-self._sf1(family, t))))

    def critical_statistic(self, family: str, alpha: float) -> float:
        """The family's largest statistic ``T_f`` above which the scores' p-value is below ``alpha`` (its threshold).

        The decision's own order statistic: ``(1 + #{M_b <= M}) / (n + 1) < alpha`` holds for ``M`` below the
        ``(K + 1)``-th smallest ``M_b``, ``K = ceil(alpha (n + 1) - 1) - 1``; infinite when no value can reach it.
        """
        n = self.omnibus.size
        k = int(np.ceil(alpha * (n + 1) - 1.0)) - 1
        if k < 0:
            return float("inf")
        m_crit = float(np.sort(self.min_p())[k])
        sf1 = -np.expm1(np.log1p(-m_crit) / self.effective_count(family))
        return float(chi2.isf(2.0 * sf1 if self.family_one_sided.get(family, False) else sf1, 1))

    def min_p(self) -> NDArray[np.float64]:
        """``min_f P_f(T_f)`` of each draw (n_boot,): the null of the scores' min-p statistic."""
        return np.min(np.stack([self.tail(f, v) for f, v in self.family_max.items()]), axis=0)

    def _sf1(self, family: str, t: float | NDArray[np.float64]) -> NDArray[np.float64]:
        """Survival function of one sub-candidate's statistic (``chi^2_1``, or half of it for one-sided)."""
        sf = chi2.sf(np.maximum(t, 0.0), 1)
        return np.asarray(np.where(np.asarray(t) > 0, 0.5 * sf, 1.0) if self.family_one_sided.get(family) else sf)


def residual_draws(base: Baseline, k: int, rng: np.random.Generator) -> NDArray[np.float64]:
    """``k`` whitened Eq. 8 noise draws with the fit's span projected out, ``(I - P) e`` (k, 2 n_out n_freq)."""
    e = whiten(eq8_noise((k, *base.data.H.shape), 1.0, rng) * base.amplitude, base.sigma)
    e -= (e @ base.q) @ base.q.T  # the residual a noise draw leaves after the refit
    return e


def _g2_draws(n: int, g2_relative_sd: float, rng: np.random.Generator) -> NDArray[np.float64]:
    """Draws of ``g_hat^2 / g^2`` (module docstring), ones when ``g`` is known."""
    if not (np.isfinite(g2_relative_sd) and g2_relative_sd > 0):
        return np.ones(n)
    return np.maximum(1.0 + g2_relative_sd * rng.standard_normal(n), 0.5)


def omnibus_p_value(
    base: Baseline, rng: np.random.Generator, n_boot: int = 1000, chunk: int = 50, g2_relative_sd: float = 0.0
) -> float:
    """Bootstrap p-value of the omnibus statistic ``||r||^2`` alone (the refit's check of ``select``)."""
    null = np.concatenate(
        [np.sum(residual_draws(base, min(chunk, n_boot - i0), rng) ** 2, axis=1) for i0 in range(0, n_boot, chunk)]
    )
    null /= _g2_draws(n_boot, g2_relative_sd, rng)
    stat = float(base.residual @ base.residual)
    return float((1 + np.sum(null >= stat)) / (n_boot + 1))


def null_draws(
    base: Baseline,
    scr: Screen,
    cells: NDArray[np.intp],
    n_cells: int,
    rng: np.random.Generator,
    n_boot: int = 1000,
    g2_relative_sd: float = 0.0,
) -> NullDraws:
    """Simulate the null of the omnibus, the scores and the map cells together (module docstring).

    ``g2_relative_sd``: relative standard error of ``g**2`` when ``g`` was estimated (0: known).
    """
    families = sorted(set(scr.families()))
    fam_idx = {f: np.array([i for i, c in enumerate(scr.families()) if c == f]) for f in families}
    one_sided = np.array([c.one_sided for c in scr.candidates])
    omni = np.empty(n_boot)
    fam_max = {f: np.empty(n_boot) for f in families}
    overall = np.empty(n_boot)
    s1 = np.zeros(n_cells)
    s2 = np.zeros(n_cells)
    u = _g2_draws(n_boot, g2_relative_sd, rng)
    for i0 in range(0, n_boot, _CHUNK):
        k = min(_CHUNK, n_boot - i0)
        e = residual_draws(base, k, rng) / np.sqrt(u[i0 : i0 + k, None])
        omni[i0 : i0 + k] = np.sum(e**2, axis=1)
        z = e @ scr.unit  # (k, n_sub)
        t = np.where(one_sided, np.maximum(z, 0.0) ** 2, z**2)
        overall[i0 : i0 + k] = t.max(axis=1)
        for f in families:
            fam_max[f][i0 : i0 + k] = t[:, fam_idx[f]].max(axis=1)
        c = np.stack([np.bincount(cells, weights=0.5 * row**2, minlength=n_cells) for row in e])
        s1 += c.sum(axis=0)
        s2 += (c**2).sum(axis=0)
    mean = s1 / n_boot
    sided = {f: bool(np.all(one_sided[fam_idx[f]])) for f in families}
    return NullDraws(omni, fam_max, overall, mean, s2 / n_boot - mean**2, sided)


@dataclass(frozen=True)
class Detection:
    """Whether the recording disagrees with the baseline model.

    Attributes
    ----------
    detected : bool
    p_value : float
        ``min(2 min(p_omnibus, p_scores), 1)``: the Bonferroni p-value of the decision.
    p_omnibus : float
    p_scores : float
        Family-wise p-value of the scores: the min-p over families (module docstring).
    chi2_per_dof : float
        ``||r||^2 / (2 n_out n_freq - n_free)``.
    alpha : float
        Stated false-alarm rate.
    """

    detected: bool
    p_value: float
    p_omnibus: float
    p_scores: float
    chi2_per_dof: float
    alpha: float


def detect(base: Baseline, scr: Screen, null: NullDraws, alpha: float = DEFAULT_ALPHA) -> Detection:
    """The decision of the module docstring from the data's statistics and their bootstrap null."""
    p_omni = null.p_value(null.omnibus, float(base.residual @ base.residual))
    # small min-p is extreme: p_value counts null >= observed, so both sides are negated
    p_scores = null.p_value(-null.min_p(), -float(min_p(scr, null))) if scr.statistic.size else 1.0
    p = min(1.0, 2.0 * min(p_omni, p_scores))
    return Detection(bool(p < alpha), p, p_omni, p_scores, base.chi2_per_dof(), alpha)


def min_p(scr: Screen, null: NullDraws) -> float:
    """The data's ``min_f P_f(T_f)`` over the families of ``null`` (module docstring)."""
    fams = scr.families()
    return min(float(null.tail(f, float(scr.statistic[scr.best_of(f)]))) for f in null.family_max if f in fams)
