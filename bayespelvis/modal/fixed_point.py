"""The paper's fixed-point eigen-solver for frequency-dependent matrices (Eqs. 9-15).

For each mode r, the state-space pencil is frozen at the mode's current damped
frequency ``omega_{r,i}`` (Eqs. 9-10),

    A_i = [[-M, 0], [0, K + K' omega_{r,i}]],   B_i = [[0, M], [M, C + D / omega_{r,i}]],

the eigenproblem ``(lambda B_i + A_i) theta = 0`` is solved (Eq. 11), the pole
``lambda_{r,i+1} = -sigma + j omega`` of mode r updates the frozen frequency
(Eqs. 12-13), until the relative changes of ``omega`` and ``sigma`` are below
``1e-6`` (Eq. 14). Damping ratio ``zeta = sigma / sqrt(omega^2 + sigma^2)`` (Eq. 15).
``(lambda B + A) theta = 0`` with ``theta = [lambda x; x]`` is the quadratic
``M lambda^2 + (C + D/omega_r) lambda + (K + K' omega_r)``, which is what is
solved here; for general terms the frozen form is each term's
:meth:`~bayespelvis.model.terms.Term.frozen`.

Start: the modes of the constant-property model (the terms without own
parameters: inertia, elastic, viscous), which the paper solves directly when
``f_k = f_c = 0`` (then no iteration is made and the iteration count is 0).

Each iteration's eigenpair of mode r is obtained by Newton's method on the
bordered system ``[Q(lambda) v = 0, c^H v = 1]`` started from the previous
eigenpair (an exact eigenpair to machine precision, at a fraction of a full
eigen-decomposition). Mode identity is checked at every iteration: the new
shape must have MAC >= ``mac_min`` with the previous one; otherwise the full
frozen eigenproblem is solved and the mode is chosen by MAC plus pole distance
(:mod:`bayespelvis.modal.tracking`), so that close modes (9/10, 15/16) keep
their identity.
"""

from __future__ import annotations

import warnings
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from bayespelvis.errors import ConvergenceWarning, ParameterError, SpectrumError
from bayespelvis.frf.modal_damping import damping_matrix
from bayespelvis.modal.tracking import normalize_shapes
from bayespelvis.model.assembly import PelvisModel

__all__ = ["PAPER_TOLERANCE", "ModalResult", "constant_modes", "fixed_point_modes"]

#: Eq. 14: relative change of frequency and of sigma.
PAPER_TOLERANCE = 1e-6


@dataclass(frozen=True)
class ModalResult:
    """Modal table of one parameter vector.

    Attributes
    ----------
    poles : (n_modes,) complex ndarray, rad/s
        ``lambda_r = -sigma_r + j omega_r``, sorted by damped frequency.
    frequency_hz : (n_modes,) ndarray, Hz
        Damped frequencies ``omega_r / 2 pi`` (Table 3).
    damping_ratio : (n_modes,) ndarray
        Eq. 15, as fractions (Table 4 prints percent).
    iterations : (n_modes,) ndarray of int
        Fixed-point iterations per mode (0 for a constant model).
    converged : (n_modes,) ndarray of bool
        Whether Eq. 14 was met within ``max_iter``.
    shapes : (n_dof, n_modes) complex ndarray
        Mode shapes (displacement part of ``theta``), largest entry 1.
    shapes_out : (n_out, n_modes) complex ndarray
        The shapes at the model's outputs, ``T shapes``.
    fallbacks : (n_modes,) ndarray of int
        Iterations where Newton's eigenpair failed the identity check and the
        full eigenproblem was solved instead.
    tolerance : float
        Tolerance of Eq. 14 used.
    """

    poles: NDArray[np.complex128]
    frequency_hz: NDArray[np.float64]
    damping_ratio: NDArray[np.float64]
    iterations: NDArray[np.int_]
    converged: NDArray[np.bool_]
    shapes: NDArray[np.complex128]
    shapes_out: NDArray[np.complex128]
    fallbacks: NDArray[np.int_]
    tolerance: float

    @property
    def n_modes(self) -> int:
        """Number of modes."""
        return int(self.poles.size)


def _quadratic_eig(
    q0: NDArray[np.float64], q1: NDArray[np.float64], q2: NDArray[np.float64]
) -> tuple[NDArray[np.complex128], NDArray[np.complex128]]:
    """Upper-half-plane eigenpairs of the real quadratic ``q2 l^2 + q1 l + q0``, sorted by Im."""
    n = q0.shape[-1]
    q2i = np.linalg.inv(q2)
    a = np.zeros((2 * n, 2 * n))
    a[:n, n:] = np.eye(n)
    a[n:, :n] = -q2i @ q0
    a[n:, n:] = -q2i @ q1
    lam, vec = np.linalg.eig(a)
    up = np.flatnonzero(lam.imag > 0)
    up = up[np.argsort(lam[up].imag)]
    if up.size != n:
        raise SpectrumError(f"expected {n} underdamped modes, found {up.size}")
    v = vec[:n, up]
    return lam[up], v / np.linalg.norm(v, axis=0)


def _frozen_matrices(
    model: PelvisModel, theta: NDArray[np.float64], omega_r: NDArray[np.float64], constant_only: bool
) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]]:
    """Real frozen ``(Q0, Q1, Q2)`` per mode, shapes (n_modes, n, n)."""
    law = model.law_scalars(theta)
    n = model.n_dof
    k = omega_r.size
    q = [np.zeros((k, n, n)) for _ in range(3)]
    mats: dict[str, NDArray[np.float64]] = {}
    for term in model.terms:
        if constant_only and term.parameters:
            continue
        if term.matrix not in mats:
            mats[term.matrix] = model.matrix(term.matrix, theta)
        a = mats[term.matrix]
        coefs = term.frozen(omega_r, law)
        for j in range(3):
            if np.any(coefs[:, j] != 0):
                q[j] += coefs[:, j, None, None] * a[None]
    if model.modal_damping is not None:  # viscous, constant in omega: frozen as itself, in the constant model too
        q[1] += damping_matrix(model, theta)[None]
    return q[0], q[1], q[2]


def _newton_eigenpairs(
    q0: NDArray[np.float64],
    q1: NDArray[np.float64],
    q2: NDArray[np.float64],
    lam: NDArray[np.complex128],
    vec: NDArray[np.complex128],
    max_steps: int = 30,
) -> tuple[NDArray[np.complex128], NDArray[np.complex128], NDArray[np.bool_]]:
    """Batched Newton refinement of quadratic eigenpairs, one per frozen problem."""
    k, n = vec.shape
    c = vec.conj()
    lam = lam.astype(complex).copy()
    v = vec.astype(complex) / np.einsum("ki,ki->k", c, vec)[:, None]
    ok = np.zeros(k, dtype=bool)
    jac = np.zeros((k, n + 1, n + 1), dtype=complex)
    for _ in range(max_steps):
        ql = q2 * (lam**2)[:, None, None] + q1 * lam[:, None, None] + q0
        dql = 2 * q2 * lam[:, None, None] + q1
        jac[:, :n, :n] = ql
        jac[:, :n, n] = np.einsum("kij,kj->ki", dql, v)
        jac[:, n, :n] = c
        res = np.zeros((k, n + 1), dtype=complex)
        res[:, :n] = -np.einsum("kij,kj->ki", ql, v)
        res[:, n] = 1.0 - np.einsum("ki,ki->k", c, v)
        step = np.linalg.solve(jac, res[..., None])[..., 0]
        v = v + step[:, :n]
        lam = lam + step[:, n]
        small = np.abs(step[:, n]) <= 1e-12 * np.abs(lam)
        if np.all(ok):
            break
        ok = small  # one more step after the update fell below 1e-12: the error is then at round-off
    # a last residual check: ||Q(lam) v|| small relative to ||Q|| ||v||
    ql = q2 * (lam**2)[:, None, None] + q1 * lam[:, None, None] + q0
    r = np.linalg.norm(np.einsum("kij,kj->ki", ql, v), axis=1)
    scale = np.linalg.norm(ql.reshape(k, -1), axis=1) * np.linalg.norm(v, axis=1)
    ok &= r <= 1e-10 * scale
    return lam, v / np.linalg.norm(v, axis=1)[:, None], ok


def constant_modes(model: PelvisModel, theta: ArrayLike) -> tuple[NDArray[np.complex128], NDArray[np.complex128]]:
    """Poles and shapes of the constant-property model (terms without own parameters).

    Returns
    -------
    poles : (n_modes,) complex ndarray, rad/s, sorted by frequency
    shapes : (n_dof, n_modes) complex ndarray, unit 2-norm
    """
    t = model.parameters.check(theta)
    q0, q1, q2 = _frozen_matrices(model, t, np.ones(1), constant_only=True)
    return _quadratic_eig(q0[0], q1[0], q2[0])


def _check_options(tol: float, max_iter: int, mac_min: float) -> None:
    if not (np.isfinite(tol) and tol > 0):
        raise ParameterError(f"tol must be a positive number, got {tol}")
    if not (isinstance(max_iter, int) and max_iter >= 1):
        raise ParameterError(f"max_iter must be a positive integer, got {max_iter!r}")
    if not 0.0 < mac_min < 1.0:
        raise ParameterError(f"mac_min must lie in (0, 1), got {mac_min}")


def _starting_modes(
    model: PelvisModel, t: NDArray[np.float64], start: ModalResult | None
) -> tuple[NDArray[np.complex128], NDArray[np.complex128]]:
    """Poles (n,) and unit shapes (n, n_dof) to iterate from: the constant-property modes or a warm start."""
    if start is None:
        lam, vec = constant_modes(model, t)
    else:
        if start.shapes.shape[0] != model.n_dof:
            raise ParameterError(f"start has shapes for {start.shapes.shape[0]} dofs, the model has {model.n_dof}")
        lam, vec = start.poles.copy(), start.shapes / np.linalg.norm(start.shapes, axis=0)
    return lam, vec.T.copy()


def _one_iteration(
    model: PelvisModel,
    t: NDArray[np.float64],
    lam: NDArray[np.complex128],
    vec: NDArray[np.complex128],
    newton: bool,
    mac_min: float,
) -> tuple[NDArray[np.complex128], NDArray[np.complex128], NDArray[np.bool_]]:
    """Eqs. 9-13 once for the given modes: frozen at their frequencies, the tracked eigenpair of each.

    Returns the new poles, shapes and whether each came from the full eigenproblem (Newton's pair refused).
    """
    q0, q1, q2 = _frozen_matrices(model, t, np.abs(lam.imag), constant_only=False)
    if newton:
        new_lam, new_vec, ok = _newton_eigenpairs(q0, q1, q2, lam, vec)
        ok &= np.abs(np.einsum("ki,ki->k", vec.conj(), new_vec)) ** 2 >= mac_min
    else:
        new_lam, new_vec, ok = lam.copy(), vec.copy(), np.zeros(lam.size, dtype=bool)
    for j in np.flatnonzero(~ok):
        cand_l, cand_v = _quadratic_eig(q0[j], q1[j], q2[j])
        m = np.abs(vec[j].conj() @ cand_v) ** 2
        dist = np.abs(cand_l - lam[j]) / np.abs(lam[j])
        best = int(np.argmin((1.0 - m) + dist))
        new_lam[j], new_vec[j] = cand_l[best], cand_v[:, best]
    return new_lam, new_vec, ~ok


def _iterate(
    model: PelvisModel,
    t: NDArray[np.float64],
    lam: NDArray[np.complex128],
    vec: NDArray[np.complex128],
    options: tuple[float, int, float, bool],
) -> tuple[NDArray[np.int_], NDArray[np.int_], NDArray[np.bool_]]:
    """The fixed point of every mode (Eq. 14 stop rule), in place on ``lam``, ``vec``; iterations, fallbacks, flags."""
    tol, max_iter, mac_min, newton = options
    n = lam.size
    iterations, fallbacks = np.zeros(n, dtype=int), np.zeros(n, dtype=int)
    converged = np.zeros(n, dtype=bool)
    active = np.arange(n)
    while active.size:
        new_lam, new_vec, fell_back = _one_iteration(model, t, lam[active], vec[active], newton, mac_min)
        if newton:
            fallbacks[active[fell_back]] += 1
        old = lam[active]
        iterations[active] += 1
        w_new, s_new = np.abs(new_lam.imag), -new_lam.real
        done = (np.abs(w_new - np.abs(old.imag)) / w_new < tol) & (np.abs(s_new - (-old.real)) / np.abs(s_new) < tol)
        lam[active], vec[active] = new_lam, new_vec
        converged[active[done]] = True
        active = active[~done & (iterations[active] < max_iter)]
    if not np.all(converged):
        bad = np.flatnonzero(~converged) + 1
        warnings.warn(
            f"fixed point did not converge within {max_iter} iterations for modes {bad.tolist()}",
            ConvergenceWarning,
            stacklevel=3,
        )
    return iterations, fallbacks, converged


def fixed_point_modes(
    model: PelvisModel,
    theta: ArrayLike,
    tol: float = PAPER_TOLERANCE,
    max_iter: int = 100,
    mac_min: float = 0.9,
    newton: bool = True,
    start: ModalResult | None = None,
) -> ModalResult:
    """Modal table by the fixed-point iteration of Eqs. 9-15.

    Parameters
    ----------
    model : PelvisModel
    theta : (n_param,) array_like
        Full parameter vector, SI units.
    tol : float
        Relative tolerance of Eq. 14 on frequency and on sigma (paper: 1e-6).
    max_iter : int
        Iterations per mode before giving up (``converged`` False, and a
        :class:`~bayespelvis.errors.ConvergenceWarning`).
    mac_min : float
        Least MAC between a mode's shapes at consecutive iterations for
        Newton's eigenpair to be accepted without the full eigenproblem.
    newton : bool
        ``False`` solves the full frozen eigenproblem at every iteration
        (the paper's literal procedure; slower, same result).
    start : ModalResult, optional
        Warm start: iterate from these modes (e.g. the result of a nearby
        parameter vector) instead of the constant-property modes. The fixed
        point is the same to within the tolerance, in fewer iterations; the
        iteration counts then no longer follow the paper's start.

    Returns
    -------
    ModalResult
    """
    _check_options(tol, max_iter, mac_min)
    t = model.parameters.check(theta)
    if t.ndim != 1:
        raise ParameterError(f"fixed_point_modes takes one parameter vector, got shape {t.shape}")
    lam, vec = _starting_modes(model, t, start)
    n = lam.size
    law = model.law_scalars(t)
    dependent = [term for term in model.terms if term.parameters]
    if start is not None or any(np.any(term.frozen(np.ones(1), law) != 0.0) for term in dependent):
        iterations, fallbacks, converged = _iterate(model, t, lam, vec, (tol, max_iter, mac_min, newton))
    else:  # no frequency-dependent term is active: the constant modes are the fixed point, 0 iterations
        iterations, fallbacks, converged = np.zeros(n, dtype=int), np.zeros(n, dtype=int), np.ones(n, dtype=bool)
    order = np.argsort(np.abs(lam.imag), kind="stable")
    lam, shapes = lam[order], normalize_shapes(vec[order].T)
    return ModalResult(
        poles=lam,
        frequency_hz=np.abs(lam.imag) / (2 * np.pi),
        damping_ratio=-lam.real / np.abs(lam),
        iterations=iterations[order],
        converged=converged[order],
        shapes=shapes,
        shapes_out=model.output_map @ shapes,
        fallbacks=fallbacks[order],
        tolerance=tol,
    )
