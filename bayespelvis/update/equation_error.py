"""Equation-error (force-balance) estimate of the parameters of any model: a start without multistart.

When the outputs observe every dof (``rank T = n_dof``; the pelvis: three
non-collinear points per bone), the dof response to the unit drive force can be
reconstructed at every line. The output laws act after ``T Z^-1 b``
(``H_out = F(omega; r) T Z^-1 b``), so they are undone on the data first:

    x_k = T^+ (H_k / F(omega_k; r)).

The model's dynamic stiffness is a sum of terms, each a frequency law on one
linear matrix (Eq. 1 for the paper, :mod:`bayespelvis.model.terms`),

    Z(omega; p, q) = sum_A c_A(omega; q) A(p),   A(p) = A_0 + sum_i p_i B_{A,i},

(``c_A`` the sum of the laws of the terms on ``A``), so for fixed law
parameters ``q`` and output-law parameters ``r`` the force balance
``Z(omega_k; p, q) x_k = b`` is *linear* in the matrix parameters ``p``:

    sum_i p_i [sum_A c_A(omega_k; q) B_{A,i} x_k] = b - sum_A c_A(omega_k; q) A_fixed x_k,

where ``A_fixed`` holds ``A_0`` and the matrix parameters that are not free.
For the paper (Eqs. 1-3) the coefficients are ``-omega^2`` (M),
``1 + f_k omega / (4 omega_max)`` (K) and ``j (omega + f_c omega_max / 4)`` (C).
The least-squares solution is unique: there are no walls between basins
because no resonance of the model is ever evaluated (the output error Eq. 6
has them, see :mod:`bayespelvis.update.landscape`). The free nonlinear
parameters ``(q, r)`` are found by a profile (variable projection): a grid over
their bounds (their prior's support within the updating box; ``grid_points``
per axis for one or two of them, fewer for more, so that the grid keeps about
``grid_points^2`` nodes) with the linear problem solved at each node, then a
Nelder-Mead refinement of the best node. Parameters that are not free keep
their given values. For the paper's model this is the 21 x 21 grid over
``f_k, f_c`` in ``[0, 2]``.

Atoms. Each line's residual is assembled from *atoms*, vectors
``v_{k,a} = W_k G_a x_c,k`` with ``G_a`` a basis matrix ``B_{A,i}`` of a free
parameter or the fixed part ``A_fixed`` of a matrix, ``x_c,k = T^+_c H_c,k`` the
part of the dof response seen by the channels of group ``c`` (channels that
share one output-law factor ``F_c``: all of them for a delay), and the drive
(``v = W_k b``). Each is multiplied by its matrix's coefficient
``c_A(omega_k; q) / F_c(omega_k; r)`` (``-1`` for the drive). Their Gram matrices
``v_k^H v_k`` are formed once per weighting, so that a profile node costs the
``(n_atoms, n_atoms)`` sum over lines and one small solve.

Noise: ``x = T^+ H_s`` carries the measurement noise into the regressors, which
biases least squares towards zero (errors in variables). With the Eq. 8 noise
amplitude known (the data's ``noise_g``), the expected noise part of the normal
matrix is subtracted (bias-compensated least squares).

Weighting: pass 1 divides each line by ``||Z(omega_k; theta_nominal)||_2``
(no resonances in the weight) and, with known noise, multiplies it by
``snr^2 / (1 + snr^2)`` (``snr`` of ``x_k``: lines buried in noise bring bias, not
information); pass 2 whitens each line's force residual with ``R Z_k^-1``,
``Z_k`` from pass 1 and ``T^T T = R^T R``, which turns the residual into the
linearised output error ``R (x_k - x_model,k)``. The estimate is a start for the
Eq. 6 fit, biased by noise in the regressors and by model error.
"""

from __future__ import annotations

import itertools
from collections.abc import Mapping, Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.optimize import lsq_linear, minimize

from bayespelvis.errors import DataError, ParameterError
from bayespelvis.frf.data import FRFData
from bayespelvis.frf.modal_damping import entry_matrices
from bayespelvis.frf.outputs import output_factor
from bayespelvis.frf.stiffness import dynamic_stiffness, term_coefficients
from bayespelvis.model.assembly import PelvisModel
from bayespelvis.update.cost import (
    DEFAULT_FACTOR_BOUNDS,
    DEFAULT_RELATIVE_BOUNDS,
    _parameter_box,
    version_parameters,
)

__all__ = ["EquationErrorEstimate", "equation_error_applicable", "equation_error_estimate", "search_range"]

#: Nodes of the pass-1 profile grid are at most ``grid_points ** 2`` (more than 2 profiled parameters: fewer per axis).
_GRID_DIMENSIONS = 2
#: Entries of the per-weighting cache of atoms (one per value of profiled parameters that a matrix depends on).
_CACHE_SIZE = 32
#: Squared residuals below this fraction of the weighted drive's energy ``sum ||W_k b||^2`` are round-off.
_ROUND_OFF = 1e-20

#: Name of the atoms of modal damping (no matrix of the model carries them).
MODAL_DAMPING_ATOM = "<modal damping>"


def _ratios(model: PelvisModel) -> tuple[str, ...]:
    """The modal-damping ratio of each entry, in entry order (a parameter may damp several ranges)."""
    return () if model.modal_damping is None else model.modal_damping.parameters


@dataclass(frozen=True)
class EquationErrorEstimate:
    """Result of :func:`equation_error_estimate`.

    Attributes
    ----------
    theta : (n_param,) ndarray
        Full parameter vector, SI units (non-free parameters from ``fixed``).
    names : tuple of str
        Free parameters.
    residual : float, m/N
        Weighted force-balance residual norm of the last pass (pass 1: ``(Z x - b) / ||Z||``;
        pass 2: the linearised output error ``R (x - Z^-1 b)``).
    profile_names : tuple of str
        The free nonlinear parameters (term and output laws) the profile ran over, in model order.
    profile_grid : tuple of (n_i,) ndarray
        Nodes of the profile along each of them, SI units.
    profile : (n_1, ..., n_d) ndarray
        Squared residual of pass 1 at each node (the variable-projection profile; empty with ``reference``).
    passes : int
        Weighted solves made (1 or 2).
    """

    theta: NDArray[np.float64]
    names: tuple[str, ...]
    residual: float
    profile_names: tuple[str, ...]
    profile_grid: tuple[NDArray[np.float64], ...]
    profile: NDArray[np.float64]
    passes: int


def equation_error_applicable(model: PelvisModel, tol: float = 1e-10) -> bool:
    """Whether the outputs observe every dof (``rank T = n_dof``), which the force balance needs.

    Parameters
    ----------
    model : PelvisModel
    tol : float
        Relative singular-value threshold of the rank.
    """
    s = np.linalg.svd(model.output_map, compute_uv=False)
    return bool(s.size >= model.n_dof and s[model.n_dof - 1] > tol * s[0])


# --------------------------------------------------------------------------- which parameter enters how


@dataclass(frozen=True)
class _Split:
    """The free parameters split by how they enter the force balance.

    Attributes
    ----------
    linear : tuple of str
        Free matrix parameters ``p`` (solved by least squares).
    scale, lower, upper : (n_lin,) ndarray
        ``p = scale x`` (SI per unit), bounds of ``x`` (as in :class:`~bayespelvis.update.cost.UpdateCost`).
    profiled : tuple of str
        Free term-law and output-law parameters ``(q, r)`` (profiled).
    low, high : (n_prof,) ndarray
        Their bounds, SI units.
    keyed : (n_key,) ndarray of int
        Positions (full vector) of the profiled parameters the atoms depend on (those of a matrix).
    groups : tuple of (n_c,) ndarray of int
        Output channels that share one output-law factor per line (:func:`_channel_groups`).
    """

    linear: tuple[str, ...]
    scale: NDArray[np.float64]
    lower: NDArray[np.float64]
    upper: NDArray[np.float64]
    profiled: tuple[str, ...]
    low: NDArray[np.float64]
    high: NDArray[np.float64]
    keyed: NDArray[np.intp]
    groups: tuple[NDArray[np.intp], ...]


def search_range(model: PelvisModel, name: str) -> tuple[float, float]:
    """The range (SI) a search explores for a parameter: its prior's support within the updating box.

    The box is :class:`~bayespelvis.update.cost.UpdateCost`'s default bounds (e.g. ``[0, 10]`` for
    a dimensionless factor, the prior's support for a delay); the paper's ``f_k, f_c`` get
    their prior ``[0, 2]``.

    Parameters
    ----------
    model : PelvisModel
    name : str

    Returns
    -------
    (float, float)
        Lower and upper bound, SI units.
    """
    _, scale, box_lo, box_hi = _parameter_box(model, name, DEFAULT_RELATIVE_BOUNDS, DEFAULT_FACTOR_BOUNDS)
    prior = model.spec.parameter(name).prior
    p_lo, p_hi = prior.support() if prior is not None else (-np.inf, np.inf)
    return max(p_lo, scale * box_lo), min(p_hi, scale * box_hi)


def _profile_bounds(model: PelvisModel, name: str, override: Mapping[str, tuple[float, float]]) -> tuple[float, float]:
    """Bounds (SI) of a profiled parameter: ``override``, else :func:`search_range`."""
    lo, hi = (float(v) for v in override[name]) if name in override else search_range(model, name)
    if not (np.isfinite(lo) and np.isfinite(hi) and lo < hi):
        raise ParameterError(f"profile bounds of {name!r} must be finite with lower < upper, got ({lo}, {hi})")
    return lo, hi


def _split_parameters(
    model: PelvisModel,
    names: Sequence[str],
    relative_bounds: tuple[float, float],
    profile_bounds: Mapping[str, tuple[float, float]],
) -> _Split:
    """Sort the free parameters into matrix parameters (linear) and law parameters (profiled).

    A parameter of a term's law or of an output law is profiled even when a
    matrix also depends on it; the others that a matrix depends on are linear.
    """
    law = {p for t in model.terms for p in t.parameters}
    out = {p for ol in model.output_laws for p in ol.parameters}
    # a modal-damping ratio is linear too: C_m = sum_e zeta_e B_e at the start's modes (_atom_matrices)
    in_matrix = {p for m in model.matrices for p in m.parameters} | set(_ratios(model))
    unknown = sorted(set(profile_bounds) - (law | out))
    if unknown:
        raise ParameterError(f"profile_bounds names {unknown}, which are not parameters of a term or output law")
    profiled = tuple(n for n in names if n in law or n in out)
    linear = tuple(n for n in names if n in in_matrix and n not in profiled)
    boxes = [_parameter_box(model, n, relative_bounds, DEFAULT_FACTOR_BOUNDS) for n in linear]
    bounds = np.array([_profile_bounds(model, n, profile_bounds) for n in profiled]).reshape(-1, 2)
    space = model.parameters
    return _Split(
        linear=linear,
        scale=np.array([b[1] for b in boxes]),
        lower=np.array([b[2] for b in boxes]),
        upper=np.array([b[3] for b in boxes]),
        profiled=profiled,
        low=bounds[:, 0],
        high=bounds[:, 1],
        keyed=space.indices([n for n in profiled if n in in_matrix]),
        groups=_channel_groups(model),
    )


def _channel_groups(model: PelvisModel) -> tuple[NDArray[np.intp], ...]:
    """A partition of the outputs into channels that share one output-law factor ``F_c(omega; r)``.

    With ``x_k = sum_c T^+_c H_c,k / F_c(omega_k; r)`` (``T^+_c`` the columns of the channels
    of group ``c``), the atoms of each group are formed once and ``1 / F_c`` joins their
    coefficients: no output-law parameter changes the atoms. Channels whose factors agree at
    two points of the output-law parameters' search ranges (:func:`search_range`) form a group:
    all channels for a delay, the named ones and the others for a gain.
    """
    channels = np.arange(model.n_out)
    names = [p for law in model.output_laws for p in law.parameters]
    if not names:
        return (channels,)
    idx = model.parameters.indices(names)
    ranges = np.array([search_range(model, p) for p in names])
    omega = model.omega_max * np.array([0.1, 0.5, 1.0])
    samples = []
    for blend in (0.3, 0.7):
        theta = model.parameters.nominal.copy()
        theta[idx] = (1.0 - blend) * ranges[:, 0] + blend * ranges[:, 1]
        f = output_factor(model, theta, omega)
        assert f is not None
        samples.append(np.broadcast_to(f, (model.n_out, omega.size)))
    signature = np.concatenate(samples, axis=1)
    keys: dict[bytes, list[int]] = {}
    for i in channels:
        keys.setdefault(signature[i].tobytes(), []).append(int(i))
    return tuple(np.array(rows, dtype=np.intp) for rows in keys.values())


# --------------------------------------------------------------------------- atoms of one weighting


@dataclass(frozen=True)
class _Atoms:
    """The atoms of the force balance for one weighting and one value of the keyed parameters.

    Attributes
    ----------
    matrix : tuple of str or None
        The matrix whose coefficient multiplies each atom (None: the drive, coefficient -1).
    group : (n_atoms,) ndarray of int
        The channel group (:attr:`_Split.groups`) whose response the atom carries (-1: the drive).
    incidence : (n_atoms, n_lin + 1) ndarray
        Atom -> column: a free parameter, or the last (known) column.
    v : (n_freq, n_dof, n_atoms) complex ndarray
        ``W_k G_a x_c,k`` with ``x_c,k = T^+_c H_c,k`` (force units), ``W_k b`` for the drive.
    gram : (n_freq, n_atoms, n_atoms) complex ndarray
        ``v_k^H v_k``.
    noise : (n_freq, n_atoms, n_atoms) complex ndarray or None
        ``tr(G_a W_k^H W_k G_b S_c)`` within a group, ``S_c = T^+_c T^+_c^T = E[dx_c dx_c^H] / g^2``
        for Eq. 8 noise (circular, independent channels), zero between groups (None without compensation).
    """

    matrix: tuple[str | None, ...]
    group: NDArray[np.intp]
    incidence: NDArray[np.float64]
    v: NDArray[np.complex128]
    gram: NDArray[np.complex128]
    noise: NDArray[np.complex128] | None


def _atom_matrices(
    model: PelvisModel, linear: Sequence[str], theta: NDArray[np.float64]
) -> tuple[tuple[str | None, ...], NDArray[np.float64], NDArray[np.float64]]:
    """The atoms' matrices ``G_a`` (n_atoms, n_dof, n_dof), their matrix names and incidence, drive last.

    Matrices that no term multiplies do not enter ``Z`` and give no atom. Modal damping
    (:mod:`bayespelvis.frf.modal_damping`) gives one atom per entry, ``B_e = M Phi_e diag(2 omega) Phi_e^T M``
    at the modes of ``theta`` with the coefficient ``j omega``: a free ratio is solved for (``C_m`` is linear in
    the ratios once the modes are held), a fixed one is known. The modes stay the start's: a start far from
    the optimum biases the ratios, which the nonlinear fit then corrects.
    """
    in_z = {t.matrix for t in model.terms}
    known = theta.copy()
    known[model.parameters.indices(linear)] = 0.0
    names: list[str | None] = []
    mats: list[NDArray[np.float64]] = []
    cols: list[int] = []
    for spec in model.matrices:
        if spec.name not in in_z:
            continue
        for i, p in enumerate(spec.parameters):
            if p in linear:
                names.append(spec.name)
                mats.append(spec.basis[i])
                cols.append(linear.index(p))
        fixed_part = model.matrix(spec.name, known)
        if np.any(fixed_part):
            names.append(spec.name)
            mats.append(fixed_part)
            cols.append(len(linear))
    for p, b in zip(_ratios(model), entry_matrices(model, theta), strict=True):  # j omega zeta_e B_e
        names.append(MODAL_DAMPING_ATOM)
        mats.append(b if p in linear else theta[model.parameters.index(p)] * b)
        cols.append(linear.index(p) if p in linear else len(linear))
    names.append(None)
    mats.append(np.zeros((model.n_dof, model.n_dof)))
    cols.append(len(linear))
    incidence = np.zeros((len(cols), len(linear) + 1))
    incidence[np.arange(len(cols)), cols] = 1.0
    return tuple(names), np.array(mats), incidence


def _build_atoms(
    model: PelvisModel,
    data: FRFData,
    split: _Split,
    theta: NDArray[np.float64],
    whiten: NDArray[np.complex128],
    compensate: bool,
) -> _Atoms:
    """Atoms, their Gram matrices and noise traces at one value of the keyed parameters.

    Parameters
    ----------
    model : PelvisModel
    data : FRFData
        Receptances (n_out, n_freq), m/N.
    split : _Split
        The free matrix parameters and the channel groups.
    theta : (n_param,) ndarray
        Values of the fixed matrix parameters (the output laws enter in :func:`_node`).
    whiten : (n_freq, n_dof, n_dof) complex ndarray
        ``W_k``: the line weights times the identity (pass 1) or ``R Z_k^-1`` (pass 2).
    compensate : bool
        Compute the noise traces of the bias compensation.
    """
    n_freq = data.omega.size
    t_pinv = np.linalg.pinv(model.output_map)  # (n_dof, n_out)
    names, mats, incidence = _atom_matrices(model, split.linear, theta)
    body = mats[:-1]  # the drive's atom (last) carries no response
    parts = [np.einsum("aij,jk->kia", body, t_pinv[:, rows] @ data.H[rows]) for rows in split.groups]
    drive = np.broadcast_to(model.input_vector.astype(complex), (n_freq, model.n_dof))[:, :, None]
    v = np.einsum("kij,kja->kia", whiten, np.concatenate([*parts, drive], axis=2))
    gram = np.einsum("kia,kib->kab", v.conj(), v)
    n_body, n_groups = body.shape[0], len(split.groups)
    noise = None
    if compensate:
        q = np.swapaxes(whiten.conj(), -1, -2) @ whiten  # W^H W
        gq = (body[None] @ q[:, None]).reshape(n_freq, n_body, -1)  # G_a W^H W
        noise = np.zeros((n_freq, n_groups * n_body + 1, n_groups * n_body + 1), dtype=complex)
        for c, rows in enumerate(split.groups):
            s_c = t_pinv[:, rows] @ t_pinv[:, rows].T
            gs = np.swapaxes(body @ s_c, -1, -2).reshape(n_body, -1)  # (G_b S_c)^T
            block = slice(c * n_body, (c + 1) * n_body)
            noise[:, block, block] = gq @ gs.T  # tr(G_a W^H W G_b S_c)
    return _Atoms(
        matrix=(*(names[:-1] * n_groups), None),
        group=np.r_[np.repeat(np.arange(n_groups), n_body), -1],
        incidence=np.vstack([*([incidence[:-1]] * n_groups), incidence[-1:]]),
        v=v,
        gram=gram,
        noise=noise,
    )


class _Weighting:
    """One weighting ``W_k`` of the force balance and its atoms, cached by the keyed parameters."""

    def __init__(
        self, model: PelvisModel, data: FRFData, split: _Split, whiten: NDArray[np.complex128], g: float
    ) -> None:
        self.model, self.data, self.split, self.whiten, self.g = model, data, split, whiten, g
        #: ``sum_k ||W_k b||^2``, the weighted drive's energy: the scale of the squared residuals
        self.energy = float(np.sum(np.abs(whiten @ model.input_vector) ** 2))
        self._cache: dict[bytes, _Atoms] = {}

    def atoms(self, theta: NDArray[np.float64]) -> _Atoms:
        """The atoms at ``theta`` (rebuilt only when a keyed parameter changed)."""
        key = theta[self.split.keyed].tobytes()
        if key not in self._cache:
            if len(self._cache) >= _CACHE_SIZE:
                self._cache.pop(next(iter(self._cache)))
            self._cache[key] = _build_atoms(self.model, self.data, self.split, theta, self.whiten, self.g > 0)
        return self._cache[key]


# --------------------------------------------------------------------------- the linear solve at one node


@dataclass(frozen=True)
class _Node:
    """The linear problem at one node: ``min ||P u + d||^2`` in the free matrix parameters ``u``."""

    gram: NDArray[np.float64]
    noise: NDArray[np.float64] | None
    coefficient: NDArray[np.complex128]
    atoms: _Atoms


def _node(weighting: _Weighting, theta: NDArray[np.float64]) -> _Node:
    """Normal equations (augmented with the known column, Gram (n_lin + 1, n_lin + 1)) at ``theta``."""
    atoms = weighting.atoms(theta)
    coef = term_coefficients(weighting.model, theta, weighting.data.omega)
    coef[MODAL_DAMPING_ATOM] = (1j * weighting.data.omega).astype(np.complex128)
    kappa = np.stack(
        [-np.ones_like(weighting.data.omega, dtype=complex) if m is None else coef[m] for m in atoms.matrix]
    )
    f = output_factor(weighting.model, theta, weighting.data.omega)
    if f is not None:  # x_k = sum_c T^+_c H_c,k / F_c(omega_k; r): the output laws undone in the coefficients
        f = np.broadcast_to(f, (weighting.model.n_out, weighting.data.omega.size))
        kappa[:-1] /= np.stack([f[rows[0]] for rows in weighting.split.groups])[atoms.group[:-1]]
    kk = kappa.conj()[:, None, :] * kappa[None, :, :]  # (a, b, F)
    e = atoms.incidence
    gram = e.T @ np.real(np.einsum("abk,kab->ab", kk, atoms.gram)) @ e
    noise = None
    if atoms.noise is not None:
        noise = weighting.g**2 * (e.T @ np.real(np.einsum("abk,kab->ab", kk, atoms.noise)) @ e)
    return _Node(gram, noise, kappa.T, atoms)


def _design(node: _Node) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Stacked real design ``[Re P; Im P]`` (2 n_freq n_dof, n_lin) and right side ``-[Re d; Im d]``."""
    p = (node.atoms.v * node.coefficient[:, None, :]).reshape(-1, node.atoms.incidence.shape[0]) @ node.atoms.incidence
    stacked = np.concatenate([p.real, p.imag])
    return stacked[:, :-1], -stacked[:, -1]


def _solve(node: _Node, split: _Split, exact: bool) -> tuple[NDArray[np.float64], float]:
    """Bounded linear least squares for the free matrix parameters at one node.

    Parameters
    ----------
    node : _Node
    split : _Split
    exact : bool
        QR on the stacked design (noise-free data, final solves) instead of the normal equations
        (the grid, and always with bias compensation, which lives in the normal equations).

    Returns
    -------
    x : (n_lin,) ndarray
        Free matrix parameters in units of ``split.scale``.
    residual : float
        Squared weighted residual (compensated when the compensation applies).
    """
    n = split.scale.size
    s = np.r_[split.scale, 1.0]
    g_aug = node.gram * np.outer(s, s)
    if node.noise is not None:
        corrected = g_aug - node.noise * np.outer(s, s)
        g_ff = corrected[:n, :n]
        usable = n == 0 or np.min(np.linalg.eigvalsh(g_ff)) > 1e-12 * np.max(np.abs(g_aug[:n, :n]))
        g_aug = corrected if usable else g_aug  # the noise would dominate: keep the uncorrected (biased) equations
        exact = exact and not usable
    norm = np.sqrt(np.diag(g_aug)[:n])
    norm[norm == 0] = 1.0
    if n == 0:
        return np.zeros(0), max(float(g_aug[0, 0]), 0.0)
    design: tuple[NDArray[np.float64], NDArray[np.float64]] | None = None
    if exact:
        design = _design(node)
        y = np.linalg.lstsq(design[0] * (split.scale / norm), design[1], rcond=None)[0]
    else:
        gn = g_aug[:n, :n] / np.outer(norm, norm)
        y = np.linalg.solve(gn, -g_aug[:n, n] / norm)
    x = y / norm
    if np.any(x < split.lower) or np.any(x > split.upper):
        design = _design(node) if design is None else design
        a_mat = design[0] * split.scale
        x = lsq_linear(a_mat / norm, design[1], bounds=(split.lower * norm, split.upper * norm), method="bvls").x
        x = x / norm
    if exact and design is not None:
        r = design[0] @ (x * split.scale) - design[1]
        return x, float(r @ r)
    u = np.r_[x, 1.0]
    return x, max(float(u @ g_aug @ u), 0.0)


# --------------------------------------------------------------------------- the profile over the nonlinear ones


def _at(base: NDArray[np.float64], idx: NDArray[np.intp], values: ArrayLike) -> NDArray[np.float64]:
    theta = base.copy()
    theta[idx] = values
    return theta


def _profile_grid(
    weighting: _Weighting, base: NDArray[np.float64], grid_points: int
) -> tuple[tuple[NDArray[np.float64], ...], NDArray[np.float64]]:
    """Pass-1 profile: the linear problem solved at every node of a grid over the profiled parameters.

    Parameters
    ----------
    weighting : _Weighting
    base : (n_param,) ndarray
        Values of the parameters that are not profiled.
    grid_points : int
        Nodes per axis with 1 or 2 profiled parameters; with ``d > 2``,
        ``floor(grid_points ** (2 / d))`` (at least 3), so that the grid keeps about ``grid_points ** 2`` nodes.

    Returns
    -------
    grid : tuple of (n_i,) ndarray, SI units
    profile : (n_1, ..., n_d) ndarray
        Squared weighted residual at each node (normal equations).
    """
    split = weighting.split
    d = len(split.profiled)
    per_axis = grid_points if d <= _GRID_DIMENSIONS else max(3, int(np.floor(grid_points ** (_GRID_DIMENSIONS / d))))
    grid = tuple(np.linspace(lo, hi, per_axis) for lo, hi in zip(split.low, split.high, strict=True))
    idx = weighting.model.parameters.indices(split.profiled)
    values = [
        _solve(_node(weighting, _at(base, idx, node)), split, exact=False)[1] for node in itertools.product(*grid)
    ]
    return grid, np.array(values).reshape(tuple(g.size for g in grid))


def _refine(
    weighting: _Weighting, base: NDArray[np.float64], start: NDArray[np.float64], step: float
) -> NDArray[np.float64]:
    """Nelder-Mead over the profiled parameters from ``start`` (SI), within their bounds; returns the best (SI).

    The search runs in units of each parameter's range (``v = (q - low) / (high - low)``,
    a simplex of edge ``step`` pointing into the box); outside the box the objective is
    the profile at the nearest point times a steep finite penalty. It stops when the
    simplex spans 1e-7 of the range and its values agree to 1e-12 of the start's value or
    to round-off (1e-20 of the weighted drive's energy: noise-free data fitted exactly).
    """
    split = weighting.split
    if not split.profiled:
        return start
    idx = weighting.model.parameters.indices(split.profiled)
    width = split.high - split.low

    def objective(v: NDArray[np.float64]) -> float:
        inside = np.clip(v, 0.0, 1.0)
        out = float(np.sum((v - inside) ** 2))
        value = _solve(_node(weighting, _at(base, idx, split.low + width * inside)), split, exact=True)[1]
        return value * (1.0 + 1e6 * out) + 1e6 * out

    v0 = (start - split.low) / width
    simplex = np.vstack([v0, v0 + np.diag(np.where(v0 + step <= 1.0, step, -step))])
    # stop when the simplex spans 1e-7 of the range and its values agree to 1e-12 of the start's (or to round-off)
    fatol = max(1e-12 * objective(v0), _ROUND_OFF * weighting.energy)
    options = {"xatol": 1e-7, "fatol": fatol, "maxiter": 200 * idx.size, "initial_simplex": simplex}
    res = minimize(objective, v0, method="Nelder-Mead", options=options)
    return np.asarray(split.low + width * np.clip(res.x, 0.0, 1.0), dtype=float)


# --------------------------------------------------------------------------- the two passes


def _noise_amplitude(model: PelvisModel, data: FRFData, noise_g: float | str | None) -> float:
    """The Eq. 8 ``g`` of the bias compensation (0: none), m/N."""
    if noise_g == "data":
        g = data.noise_g if model.spec.noise_kind == "receptance" else None
    elif noise_g is None or isinstance(noise_g, (int, float)):
        g = None if noise_g is None else float(noise_g)
    else:
        raise ParameterError(f"noise_g {noise_g!r} must be a number, 'data' or None")
    if g is not None and not (np.isfinite(g) and g >= 0):
        raise ParameterError(f"noise_g must be a finite number >= 0, got {g}")
    return float(g) if g else 0.0


def _pass1_weights(model: PelvisModel, data: FRFData, base: NDArray[np.float64], g: float) -> NDArray[np.complex128]:
    """Pass-1 ``W_k`` (n_freq, n_dof, n_dof): ``I / ||Z(omega_k; theta_nominal)||_2``, times ``snr^2 / (1 + snr^2)``."""
    w = data.omega
    line_w = 1.0 / np.linalg.norm(dynamic_stiffness(model, model.parameters.nominal, w), ord=2, axis=(1, 2))
    if g > 0:
        # lines whose dof response is buried in noise carry bias more than information: Wiener-like weights
        t_pinv = np.linalg.pinv(model.output_map)
        f = output_factor(model, base, w)
        inv_f2 = np.ones_like(data.H.real) if f is None else np.broadcast_to(1.0 / np.abs(f) ** 2, data.H.shape)
        x = t_pinv @ (data.H if f is None else data.H / f)  # (n_dof, F)
        noise = np.sqrt(np.sum(t_pinv**2, axis=0) @ inv_f2)  # sqrt(tr E[dx dx^H]) / g per line
        snr = np.linalg.norm(x, axis=0) / (g * noise)
        line_w = line_w * snr**2 / (1.0 + snr**2)
    return np.asarray(line_w[:, None, None] * np.eye(model.n_dof), dtype=complex)


def _pass2_weights(
    model: PelvisModel, theta: NDArray[np.float64], omega: NDArray[np.float64]
) -> NDArray[np.complex128]:
    """Pass-2 ``W_k = R Z_k^-1`` (n_freq, n_dof, n_dof), ``T^T T = R^T R``: the linearised output error."""
    r_chol = np.linalg.cholesky(model.output_map.T @ model.output_map).T
    return np.asarray(r_chol @ np.linalg.inv(dynamic_stiffness(model, theta, omega)), dtype=complex)


def _pass_one(
    model: PelvisModel, data: FRFData, split: _Split, base: NDArray[np.float64], g: float, grid_points: int
) -> tuple[NDArray[np.float64], float, tuple[NDArray[np.float64], ...], NDArray[np.float64]]:
    """Pass 1: the profile grid, Nelder-Mead from its best node, the linear solve there.

    Returns
    -------
    theta : (n_param,) ndarray
        The pass-1 estimate, SI units.
    residual : float
        Its squared weighted residual.
    grid, profile
        As :func:`_profile_grid`.
    """
    weighting = _Weighting(model, data, split, _pass1_weights(model, data, base, g), g)
    grid, profile = _profile_grid(weighting, base, grid_points)
    node = np.unravel_index(int(np.argmin(profile)), profile.shape)
    best = np.array([axis[i] for axis, i in zip(grid, node, strict=True)])
    theta, res = _finish(weighting, base, _refine(weighting, base, best, _step(grid_points)))
    return theta, res, grid, profile


def _step(grid_points: int) -> float:
    """First simplex edge of the refinement: half a grid spacing, in units of each parameter's range."""
    return 0.5 / (grid_points - 1)


def _finish(
    weighting: _Weighting, base: NDArray[np.float64], profiled: NDArray[np.float64]
) -> tuple[NDArray[np.float64], float]:
    """Full vector (SI) with the profiled values and the linear solution at them, and its squared residual."""
    split = weighting.split
    space = weighting.model.parameters
    theta = _at(base, space.indices(split.profiled), profiled)
    x, res = _solve(_node(weighting, theta), split, exact=True)
    theta[space.indices(split.linear)] = x * split.scale
    return theta, res


def _check_options(
    model: PelvisModel, data: FRFData, passes: int, reference: ArrayLike | None, grid_points: int
) -> None:
    if not equation_error_applicable(model):
        raise DataError("the equation-error estimate needs outputs that observe every dof (rank T = n_dof)")
    if data.kind != "receptance" or data.n_out != model.n_out:
        raise DataError(f"need {model.n_out} receptances, got {data.n_out} FRFs of kind {data.kind!r}")
    if passes not in (1, 2):
        raise ParameterError(f"passes must be 1 or 2, got {passes!r}")
    if reference is not None and passes != 2:
        raise ParameterError("a reference model is used by pass 2: give passes=2")
    if not (isinstance(grid_points, int) and grid_points >= 2):
        raise ParameterError(f"grid_points must be an integer >= 2, got {grid_points!r}")


def equation_error_estimate(
    model: PelvisModel,
    data: FRFData,
    version: str | Sequence[str] | None = None,
    fixed: ArrayLike | None = None,
    profile_bounds: Mapping[str, tuple[float, float]] | None = None,
    grid_points: int = 21,
    passes: int = 2,
    relative_bounds: tuple[float, float] = DEFAULT_RELATIVE_BOUNDS,
    noise_g: float | str | None = "data",
    reference: ArrayLike | None = None,
) -> EquationErrorEstimate:
    """Parameters from the force balance ``Z(omega; p, q) T^+ (H / F(omega; r)) = b``, linear in ``p``.

    Parameters
    ----------
    model : PelvisModel
        Any model whose outputs observe every dof (:func:`equation_error_applicable`).
    data : FRFData
        Receptances (m/N), one per model output, in the model's output order.
    version : str or sequence of str, optional
        A version of the model file (default: its default version) or free parameter names.
        Free matrix parameters are solved for; free term-law and output-law parameters are profiled.
    fixed : (n_param,) array_like, optional
        Values (SI) of the parameters that are not free (default: nominal).
    profile_bounds : mapping of str to (float, float), optional
        Bounds (SI) of profiled parameters (default: each one's prior support within the updating box).
    grid_points : int
        Nodes per profiled parameter in the pass-1 grid (fewer per axis with more than 2 of them).
    passes : int
        1 (scalar line weights) or 2 (plus the whitening ``R Z_k^-1`` with the pass-1 model).
    relative_bounds : (float, float)
        Bounds of the matrix parameters as multiples of their scale (nominal); a bounded
        linear least squares is solved when the unbounded solution leaves them.
    noise_g : float, "data" or None, m/N
        Eq. 8 noise amplitude for the bias compensation of the normal equations
        (``"data"``: the data's ``noise_g``, none when the model file's ``noise_kind`` is not receptance:
        the compensation assumes one amplitude in the receptances; None: no compensation).
    reference : (n_param,) array_like, optional
        Whiten with this model instead of the pass-1 estimate (pass 1 is skipped):
        repeated with the latest optimum, this is the iterative equation error.

    Returns
    -------
    EquationErrorEstimate

    Raises
    ------
    DataError
        If the data are not receptances with one FRF per output, or the outputs do not observe every dof.
    ParameterError
        If an option is invalid.
    """
    _check_options(model, data, passes, reference, grid_points)
    g = _noise_amplitude(model, data, noise_g)
    space = model.parameters
    names = version_parameters(model, version)
    split = _split_parameters(model, names, relative_bounds, profile_bounds or {})
    base = space.nominal.copy() if fixed is None else space.check(fixed).astype(float).copy()
    if base.ndim != 1:
        raise ParameterError(f"fixed must be one full parameter vector, got shape {base.shape}")
    if reference is None:
        est, res, grid, profile = _pass_one(model, data, split, base, g, grid_points)
        done = 1
    else:
        est = space.check(reference).astype(float)
        if est.ndim != 1:
            raise ParameterError(f"reference must be one full parameter vector, got shape {est.shape}")
        grid, profile = tuple(np.zeros(0) for _ in split.profiled), np.zeros((0,) * max(len(split.profiled), 1))
        res, done = np.inf, 0
    if passes == 2:  # whitened with the pass-1 (or the reference) model: the linearised output error
        w2 = _Weighting(model, data, split, _pass2_weights(model, est, data.omega), g)
        est, res = _finish(w2, base, _refine(w2, base, est[space.indices(split.profiled)], _step(grid_points)))
        done += 1
    return EquationErrorEstimate(
        theta=est,
        names=names,
        residual=float(np.sqrt(res)),
        profile_names=split.profiled,
        profile_grid=grid,
        profile=profile,
        passes=done,
    )
