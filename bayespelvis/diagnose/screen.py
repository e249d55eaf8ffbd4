"""Score (Lagrange-multiplier) tests of every candidate at the baseline fit.

For a sub-candidate adding one parameter ``psi`` (null value ``psi_0``: the
baseline), the log-likelihood ``-||r||^2 / 2`` in whitened coordinates
(:mod:`bayespelvis.diagnose.baseline`) has the score
``U = -s^T r`` with ``s = dr/dpsi`` at the fit, the column of the extended
model's Jacobian (the candidate built as a model file, its parameter at
``psi_0``: one implementation of the physics). With the baseline parameters
re-fitted, the information is the projected ``I = ||(I - P) s||^2`` and the
score test is ``z = U / sqrt(I)``; since ``P r = 0`` at the fit,
``s^T r = ((I - P) s)^T r``. Two-sided: ``T = z^2 ~ chi^2_1``; one-sided
(``psi >= psi_0``, a mass or a stiffness that can only be added):
``T = max(z, 0)^2``, the ``chi-bar^2`` mixture. The family-wise null of the
largest ``T`` over a family's sub-candidates (grids of frequencies, channels), and
the min-p over families, are simulated in :mod:`bayespelvis.diagnose.detect`.

A candidate is detectable from ``psi - psi_0 = z_crit / ||(I - P) s||``
(its *threshold*, the effect whose expected ``z`` reaches its family's critical
value, :meth:`~bayespelvis.diagnose.detect.NullDraws.critical_statistic`);
the cosine between two candidates' projected signatures measures how
collinear, and therefore how hard to tell apart, they are.
"""

from __future__ import annotations

import json
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from bayespelvis.diagnose.baseline import Baseline, whiten
from bayespelvis.diagnose.candidates import SubCandidate
from bayespelvis.frf.derivatives import frf_jacobian
from bayespelvis.model.assembly import PelvisModel, build_model
from bayespelvis.model.spec import extended

__all__ = ["Screen", "extended_model", "extended_theta", "screen"]


@dataclass(frozen=True)
class Screen:
    """Score tests of the sub-candidates at one baseline.

    Attributes
    ----------
    candidates : tuple of SubCandidate
    z : (n_sub,) ndarray
        Score in units of its SD (positive: toward ``psi > psi_0``).
    statistic : (n_sub,) ndarray
        ``T``: ``z^2`` (two-sided) or ``max(z, 0)^2`` (one-sided).
    unit : (2 n_out n_freq, n_sub) ndarray
        Projected signatures ``(I - P) s``, normalised to length 1.
    norm : (n_sub,) ndarray
        ``||(I - P) s||``, per unit of ``psi``: the square root of the efficient information.
    psi_one_step : (n_sub,) ndarray
        One-step estimate ``psi_0 + z / norm`` (the linearised refit).
    """

    candidates: tuple[SubCandidate, ...]
    z: NDArray[np.float64]
    statistic: NDArray[np.float64]
    unit: NDArray[np.float64]
    norm: NDArray[np.float64]
    psi_one_step: NDArray[np.float64]

    def families(self) -> tuple[str, ...]:
        """Family of each sub-candidate."""
        return tuple(c.family for c in self.candidates)

    def best_of(self, family: str) -> int:
        """Index of the family's sub-candidate with the largest statistic."""
        idx = [i for i, c in enumerate(self.candidates) if c.family == family]
        return idx[int(np.argmax(self.statistic[idx]))]

    def collinearity(self, indices: Sequence[int]) -> NDArray[np.float64]:
        """``|cos|`` between the projected signatures of some sub-candidates (k, k)."""
        u = self.unit[:, list(indices)]
        return np.asarray(np.abs(u.T @ u))


_MODEL_CACHE: dict[str, tuple[PelvisModel, PelvisModel]] = {}


def extended_model(base: PelvisModel, candidate: SubCandidate, for_screening: bool = False) -> PelvisModel:
    """The base model with the candidate's fragment (its screening bank with ``for_screening``), cached.

    The cache keeps each base with its extension: an ``id`` is only unique among live objects, so a key of a
    freed base could otherwise return another model's extension.
    """
    fragment = candidate.screen_fragment if for_screening and candidate.screen_fragment else candidate.fragment
    key = f"{id(base)}|" + json.dumps(fragment, sort_keys=True)
    hit = _MODEL_CACHE.get(key)
    if hit is not None and hit[0] is base:
        return hit[1]
    model = build_model(extended(base.spec, fragment, name=f"{base.spec.name}+{candidate.family}"))
    if len(_MODEL_CACHE) > 256:
        _MODEL_CACHE.clear()
    _MODEL_CACHE[key] = (base, model)
    return model


def extended_theta(
    model: PelvisModel, base_theta: NDArray[np.float64], base: PelvisModel, candidate: SubCandidate, tested: str = ""
) -> NDArray[np.float64]:
    """Full vector of the extended model: the base fit, held values, the tested parameter at its null, nominals."""
    theta = model.parameters.nominal.copy()
    theta[model.parameters.indices(base.parameters.names)] = base_theta
    for name, value in candidate.held.items():
        if name in model.parameters.names:
            theta[model.parameters.index(name)] = value
    theta[model.parameters.index(tested or candidate.parameter)] = candidate.null_value
    return theta


def _signatures(base: Baseline, group: Sequence[SubCandidate]) -> NDArray[np.float64]:
    """Whitened derivatives (2NF, k) of the FRFs by the tested parameters of candidates sharing one fragment."""
    first = group[0]
    screening = first.screen_fragment is not None
    model = extended_model(base.model, first, for_screening=screening)
    tested = tuple(c.screen_parameter if screening else c.parameter for c in group)
    theta = extended_theta(model, base.theta, base.model, first, tested[0])
    for c, name in zip(group, tested, strict=True):
        theta[model.parameters.index(name)] = c.null_value
    _, dh = frf_jacobian(model, theta, base.data.omega, parameters=tested)
    return whiten(dh[:, base.rows], base.sigma).T


def screen(base: Baseline, candidates: Sequence[SubCandidate]) -> Screen:
    """Score tests of every sub-candidate at the baseline (module docstring)."""
    groups: dict[str, list[int]] = {}
    for i, c in enumerate(candidates):
        groups.setdefault(json.dumps(c.screen_fragment or c.fragment, sort_keys=True), []).append(i)
    cols = np.empty((base.n_residuals, len(candidates)))
    for idx in groups.values():
        cols[:, idx] = _signatures(base, [candidates[i] for i in idx])
    proj = base.project_out(cols)
    norm = np.linalg.norm(proj, axis=0)
    safe = np.where(norm > 0, norm, 1.0)
    unit = proj / safe
    z = np.where(norm > 0, -(unit.T @ base.residual), 0.0)
    one_sided = np.array([c.one_sided for c in candidates])
    stat = np.where(one_sided, np.maximum(z, 0.0) ** 2, z**2)
    null = np.array([c.null_value for c in candidates])
    return Screen(tuple(candidates), z, stat, unit, norm, null + z / safe)
