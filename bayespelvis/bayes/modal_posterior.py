"""Posterior distributions of the modal parameters: posterior draws through the eigen-solvers.

Each thinned posterior draw is pushed through the fixed-point solver of Eqs.
9-15 (the paper's "theoretical" modal parameters) and through the exact poles
of the constant complex quadratic. Modes are labelled by pairing each draw's
modes with a reference mode set (the truth when known, else the MAP) by MAC
plus pole distance (:func:`~bayespelvis.modal.tracking.pair_modes`), so that
close modes (9/10, 15/16) keep their labels even where a draw swaps their
frequency order. The fixed point of each draw is warm-started from the
reference modes.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from bayespelvis.errors import ModelError, ParameterError
from bayespelvis.modal.exact import exact_poles
from bayespelvis.modal.fixed_point import ModalResult, fixed_point_modes
from bayespelvis.modal.tracking import normalize_shapes, pair_modes
from bayespelvis.model.assembly import PelvisModel

__all__ = ["ModalPosterior", "modal_posterior"]


@dataclass(frozen=True)
class ModalPosterior:
    """Modal parameters of posterior draws, labelled by the reference modes.

    Attributes
    ----------
    theta : (n_draws, n_param) ndarray
        The full parameter vectors used (SI).
    frequency_hz, damping_ratio : (n_draws, n_modes) ndarray
        Fixed-point (Eqs. 9-15) frequencies (Hz) and damping ratios (fractions).
    exact_frequency_hz, exact_damping_ratio : (n_draws, n_modes) ndarray
        The same from the exact poles.
    mac : (n_draws, n_modes) ndarray
        MAC of each labelled mode with the reference.
    swaps : (n_draws,) ndarray of bool
        Draws whose frequency order differs from the reference labels.
    reference : ModalResult
        The mode set that defines the labels.
    method : {"fixed point", "exact poles"}
        What ``frequency_hz`` and ``damping_ratio`` come from: the fixed point, or, for a model the fixed point
        has no solution for (a finite-element beam with a loss factor) but which has exact poles, those.
    """

    theta: NDArray[np.float64]
    frequency_hz: NDArray[np.float64]
    damping_ratio: NDArray[np.float64]
    exact_frequency_hz: NDArray[np.float64]
    exact_damping_ratio: NDArray[np.float64]
    mac: NDArray[np.float64]
    swaps: NDArray[np.bool_]
    reference: ModalResult
    method: str = "fixed point"

    @property
    def n_draws(self) -> int:
        """Number of draws."""
        return int(self.theta.shape[0])

    def summary(self) -> list[dict[str, dict[str, float]]]:
        """Mean and SD of frequency and damping per mode (the ``modes`` list of ``sample --json``)."""
        out = []
        for r in range(self.frequency_hz.shape[1]):
            out.append(
                {
                    "frequency_hz": {
                        "mean": float(self.frequency_hz[:, r].mean()),
                        "sd": float(self.frequency_hz[:, r].std(ddof=1)),
                    },
                    "damping_ratio": {
                        "mean": float(self.damping_ratio[:, r].mean()),
                        "sd": float(self.damping_ratio[:, r].std(ddof=1)),
                    },
                }
            )
        return out


def modal_posterior(
    model: PelvisModel,
    thetas: ArrayLike,
    reference: ArrayLike,
    n_draws: int | None = 1000,
    rng: np.random.Generator | None = None,
    exact: bool = True,
) -> ModalPosterior:
    """Push posterior draws through the fixed-point solver (and the exact poles).

    Parameters
    ----------
    model : PelvisModel
    thetas : (n, n_param) array_like
        Full parameter vectors of posterior draws (SI).
    reference : (n_param,) array_like
        Parameter vector whose modes define the labels (truth or MAP).
    n_draws : int, optional
        Random subset of the draws to use (default 1000; None: all).
    rng : numpy.random.Generator, optional
        For the subset (required when subsetting).
    exact : bool
        Also compute the exact poles.
    """
    t = model.parameters.check(thetas)
    if t.ndim != 2:
        raise ParameterError(f"thetas must be a batch (n, {model.parameters.size}), got shape {t.shape}")
    if n_draws is not None and n_draws < t.shape[0]:
        if rng is None:
            raise ParameterError("choosing a subset of the draws needs an explicit rng")
        t = t[np.sort(rng.choice(t.shape[0], size=n_draws, replace=False))]
    ref_theta = model.parameters.check(reference)
    try:
        return _push(model, t, fixed_point_modes(model, ref_theta), _fixed_point, exact)
    except ModelError:
        if not model.polynomial:
            raise
        # the fixed point failed at the reference or at a draw: Eqs. 9-10 frozen at a beam's low mode overdamp
        # its high modes (a loss factor's eta K / omega_r); the exact poles are the modal parameters then
        return _push(model, t, _exact_modes(model, ref_theta), _exact_modes, False)


def _push(
    model: PelvisModel,
    t: NDArray[np.float64],
    ref: ModalResult,
    solve: Callable[[PelvisModel, NDArray[np.float64], ModalResult], ModalResult],
    exact: bool,
) -> ModalPosterior:
    """The draws ``t`` through ``solve``, labelled by the reference modes (and through the exact poles)."""
    n = ref.n_modes
    f = np.empty((t.shape[0], n))
    z = np.empty_like(f)
    fe = np.full_like(f, np.nan)
    ze = np.full_like(f, np.nan)
    macs = np.empty_like(f)
    swaps = np.zeros(t.shape[0], dtype=bool)
    for i, th in enumerate(t):
        # warm start from the reference modes: same fixed point (within the 1e-6 tolerance, 1000 times below
        # the posterior spread of the frequencies) in 2-3 instead of 4-6 iterations
        r = solve(model, th, ref)
        p = pair_modes(ref.poles, ref.shapes, r.poles, r.shapes)
        f[i] = r.frequency_hz[p.index_b]
        z[i] = r.damping_ratio[p.index_b]
        macs[i] = p.mac
        swaps[i] = bool(np.any(p.index_b != np.arange(n)))
        if exact:
            ep = exact_poles(model, th)
            q = pair_modes(ref.poles, ref.shapes, ep.upper, ep.shapes[:, :n])
            fe[i] = ep.frequency_hz[q.index_b]
            ze[i] = ep.damping_ratio[q.index_b]
    if solve is _exact_modes:
        return ModalPosterior(t, f, z, f.copy(), z.copy(), macs, swaps, ref, method="exact poles")
    return ModalPosterior(t, f, z, fe, ze, macs, swaps, ref)


def _fixed_point(model: PelvisModel, theta: NDArray[np.float64], ref: ModalResult) -> ModalResult:
    return fixed_point_modes(model, theta, start=ref)


def _exact_modes(model: PelvisModel, theta: NDArray[np.float64], ref: ModalResult | None = None) -> ModalResult:
    """The exact poles (refined) as a :class:`ModalResult`, no iterations.

    Refined, since the unrefined poles err by ~1e-14 of the largest one: a beam's 0.5 Hz suspension mode then has
    its damping ratio 5e-4 off.
    """
    ep = exact_poles(model, theta)
    n = ep.n_modes
    shapes = normalize_shapes(ep.shapes[:, :n])
    zeros = np.zeros(n, dtype=int)
    return ModalResult(
        poles=ep.upper,
        frequency_hz=ep.frequency_hz,
        damping_ratio=ep.damping_ratio,
        iterations=zeros,
        converged=np.ones(n, dtype=bool),
        shapes=shapes,
        shapes_out=model.output_map @ shapes,
        fallbacks=zeros,
        tolerance=0.0,
    )
