"""Analytic FRF derivatives with respect to every model parameter.

``dH/dp = -T Z^-1 (dZ/dp) Z^-1 b``. Every assembled matrix is linear in its
parameters, so for a matrix parameter ``p`` of matrix ``A``,
``dZ/dp = c_A(omega) dA/dp`` (``c_A`` the summed coefficient of the terms on
``A``); for a law parameter ``q`` (``f_k``, ``f_c``), ``dZ/dq = sum_t dc_t/dq A_t``.
``Z`` is complex symmetric, so ``T Z^-1 = (Z^-1 T^T)^T`` and one solve with
``1 + n_out`` right-hand sides per line gives all derivatives.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
from numpy.typing import ArrayLike, NDArray

from bayespelvis.errors import ParameterError
from bayespelvis.frf.modal_route import modal_applicable, modal_basis, modal_resolvent
from bayespelvis.frf.stiffness import check_omega, dynamic_stiffness, term_coefficients
from bayespelvis.model.assembly import PelvisModel

__all__ = ["frf_jacobian"]


def frf_jacobian(
    model: PelvisModel,
    theta: ArrayLike,
    omega: ArrayLike,
    parameters: Sequence[str] | None = None,
    method: str = "auto",
) -> tuple[NDArray[np.complex128], NDArray[np.complex128]]:
    """FRFs and their derivatives with respect to parameters.

    Parameters
    ----------
    model : PelvisModel
    theta : (n_param,) array_like
        Full parameter vector, SI units.
    omega : (n_freq,) array_like, rad/s
    parameters : sequence of str, optional
        Names to differentiate by (default: all of ``model.parameters``).
    method : {"auto", "modal", "direct"}
        ``"modal"``: Woodbury in the undamped modal basis (default when it applies).

    Returns
    -------
    H : (n_out, n_freq) complex ndarray, m/N
    dH : (n_p, n_out, n_freq) complex ndarray, m/N per unit of each parameter (SI)
    """
    if method not in ("auto", "modal", "direct"):
        raise ParameterError(f"method {method!r} must be one of ('auto', 'modal', 'direct')")
    t = model.parameters.check(theta)
    if t.ndim != 1:
        raise ParameterError(f"frf_jacobian takes one parameter vector, got shape {t.shape}")
    w = check_omega(omega)
    names = tuple(model.parameters.names if parameters is None else parameters)
    model.parameters.indices(names)
    use_modal = method == "modal" or (method == "auto" and modal_applicable(model))
    tb = t[None, :]
    coef = {k: v[0] for k, v in term_coefficients(model, tb, w).items()}
    law = model.law_values(t)

    if use_modal:
        basis = modal_basis(model, tb)
        rhs = np.concatenate([basis.bq[:, :, None], np.swapaxes(basis.tq, -1, -2)], axis=2)
        sol = modal_resolvent(basis, {k: v[None] for k, v in coef.items()}, rhs)[0]  # (F, n, 1+n_out)
        x, yt = sol[..., 0], sol[..., 1:]  # modal coordinates
        p = basis.p[0]
        h = np.swapaxes(x @ basis.tq[0].T, 0, 1)

        def project(a: NDArray[np.float64]) -> NDArray[np.float64]:
            return p.T @ a @ p  # also batched: (k, n, n)
    else:
        z = dynamic_stiffness(model, t, w)
        rhs0 = np.concatenate([model.input_vector[:, None], model.output_map.T], axis=1).astype(complex)
        sol = np.linalg.solve(z, np.broadcast_to(rhs0, (w.size, *rhs0.shape)))
        x, yt = sol[..., 0], sol[..., 1:]
        h = np.swapaxes(x @ model.output_map.T, 0, 1)

        def project(a: NDArray[np.float64]) -> NDArray[np.float64]:
            return a

    # V[p] = (dZ/dp) x for every parameter, (n_p, F, n); then dH[p] = -(Z^-1 T^T)^T V[p], one batched product
    v = np.zeros((len(names), w.size, x.shape[-1]), dtype=complex)
    xt = x.T
    for spec in model.matrices:
        rows = [i for i, name in enumerate(names) if name in spec.parameters]
        if not rows or spec.name not in coef:
            continue
        dmat = spec.basis[[spec.parameters.index(names[i]) for i in rows]]
        v[rows] += coef[spec.name][None, :, None] * np.swapaxes(project(dmat) @ xt, 1, 2)
    matrix_cache: dict[str, NDArray[np.float64]] = {}
    for term in model.terms:
        for name in term.parameters:
            if name not in names:
                continue
            if term.matrix not in matrix_cache:
                matrix_cache[term.matrix] = project(model.matrix(term.matrix, t))
            dc = term.coefficient_derivative(w, law, name)
            v[names.index(name)] += dc[:, None] * (x @ matrix_cache[term.matrix].T)
    dh = -np.transpose(np.swapaxes(v, 0, 1) @ yt, (1, 2, 0))  # (n_p, n_out, F)
    return h, dh
