"""Assembly of ``M``, grounded ``K``, ``C``, the output map and the input vector.

Every assembled matrix is linear in its physical parameters,
``A(theta) = sum_p theta_p B_p`` (:class:`LinearMatrix`), so its derivative
``dA/dtheta_p = B_p`` is exact and exposed. Conventions are those of
``shared/models/README.md``:

* mass: ``diag(m, m, m, m r_x^2, m r_y^2, m r_z^2)`` per body;
* spring between point ``a`` of body A and ``b`` of body B: ``n = (a - b)/|a - b|``,
  ``g = g_A(a, n) - g_B(b, n)``, contribution ``k g g^T``;
* dashpot at joint point ``p`` with direction ``d``: ``g = g_A(p, d) - g_B(p, d)``,
  contribution ``c g g^T``; all sacroiliac dashpots of one side share ``c_s`` of
  that side, the symphysis ones share ``c_p``;
* grounding (Section 4.1): the 6 diagonal stiffness terms of the sacrum dofs
  are multiplied by ``grounding_factor`` (1.01) -- linear in ``K``, so applied
  to each basis matrix;
* outputs: the 3 left-ilium points in x, y, z, the same mirrored on the right
  ilium, the 3 sacrum points, then the drive point along the drive direction
  (28); input: unit force on the left ilium at the drive point along the drive
  direction.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field, replace

import numpy as np
from numpy.typing import ArrayLike, NDArray

from bayespelvis.errors import ModelError, ParameterError
from bayespelvis.model.geometry import BODIES, N_DOF, mirror, projection
from bayespelvis.model.parameters import ParameterSpace
from bayespelvis.model.spec import LIGAMENTS, SYMPHYSIS_LIGAMENTS, ModelSpec, load_model
from bayespelvis.model.terms import Term, paper_terms

__all__ = [
    "Channel",
    "LinearMatrix",
    "PelvisModel",
    "SystemMatrices",
    "build_model",
    "default_model",
]


@dataclass(frozen=True)
class LinearMatrix:
    """A symmetric system matrix linear in named parameters, ``A = sum_p theta_p B_p``.

    Parameters
    ----------
    name : str
        ``"M"``, ``"K"``, ``"C"`` or the name of an added matrix.
    parameters : tuple of str
        Names of the parameters ``p`` (entries of the model's parameter space).
    basis : (n_p, n_dof, n_dof) ndarray
        ``dA/dtheta_p``, symmetric.
    factors : (n_rank, n_dof) ndarray, optional
        Vectors ``g_i`` with ``A = sum_i w_i g_i g_i^T``, when the matrix is a sum
        of rank-one terms (dashpots); lets FRF solvers use its low rank.
    weights : (n_p, n_rank) ndarray, optional
        ``w_i = sum_p theta_p weights[p, i]``.
    """

    name: str
    parameters: tuple[str, ...]
    basis: NDArray[np.float64]
    factors: NDArray[np.float64] | None = None
    weights: NDArray[np.float64] | None = None
    diagonal: bool = field(init=False)
    _flat: NDArray[np.float64] = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        b = np.array(self.basis, dtype=float)
        if b.ndim != 3 or b.shape[0] != len(self.parameters) or b.shape[1] != b.shape[2]:
            raise ModelError(
                f"matrix {self.name!r}: basis has shape {b.shape}, expected ({len(self.parameters)}, n, n)"
            )
        if not np.allclose(b, b.transpose(0, 2, 1), rtol=0, atol=1e-12 * max(1.0, np.abs(b).max())):
            raise ModelError(f"matrix {self.name!r}: basis matrices must be symmetric")
        b.setflags(write=False)
        object.__setattr__(self, "basis", b)
        off = b.copy()
        off[:, np.arange(b.shape[1]), np.arange(b.shape[1])] = 0.0
        object.__setattr__(self, "diagonal", not np.any(off))
        object.__setattr__(self, "_flat", b.reshape(b.shape[0], -1))

    def evaluate(self, values: NDArray[np.float64]) -> NDArray[np.float64]:
        """The matrix for parameter values (n_p,) or a batch (n_batch, n_p)."""
        n = self.basis.shape[1]
        return (values @ self._flat).reshape(*values.shape[:-1], n, n)


@dataclass(frozen=True)
class Channel:
    """A measurement or excitation channel: a point of a body and a direction.

    Attributes
    ----------
    label : str
        E.g. ``"ilium_L.p1.x"`` or ``"drive"``.
    body : str
    point : (3,) ndarray, m
    direction : (3,) ndarray
        Unit vector.
    node : int
        Node number used in UFF files (one per point, 1-based).
    """

    label: str
    body: str
    point: NDArray[np.float64]
    direction: NDArray[np.float64]
    node: int


@dataclass(frozen=True)
class SystemMatrices:
    """Assembled matrices of one parameter vector (SI units).

    Attributes
    ----------
    M : (18, 18) ndarray, kg and kg m^2
    K : (18, 18) ndarray, N/m, N, N m (grounded)
    C : (18, 18) ndarray, N s/m ...
    """

    M: NDArray[np.float64]
    K: NDArray[np.float64]
    C: NDArray[np.float64]


@dataclass(frozen=True)
class PelvisModel:
    """The assembled pelvis model: parameter space, linear matrices, terms, outputs.

    Build it with :func:`build_model` (or :func:`default_model`). Parameter
    vectors are full vectors over :attr:`parameters` (20 names by default).

    Attributes
    ----------
    spec : ModelSpec
        The model file it came from.
    parameters : ParameterSpace
        Names, kinds and nominal values (Table 1, ``f_k = f_c = 0``).
    matrices : tuple of LinearMatrix
        ``M``, ``K``, ``C`` and any added matrix.
    terms : tuple of Term
        Terms of the dynamic stiffness (Eq. 1 by default).
    output_map : (n_out, 18) ndarray
        Receptance outputs ``y = T q`` (28 by default).
    input_vector : (18,) ndarray
        Generalised force of a unit drive force.
    outputs : tuple of Channel
    drive : Channel
    omega_max : float, rad/s
    """

    spec: ModelSpec
    parameters: ParameterSpace
    matrices: tuple[LinearMatrix, ...]
    terms: tuple[Term, ...]
    output_map: NDArray[np.float64]
    input_vector: NDArray[np.float64]
    outputs: tuple[Channel, ...]
    drive: Channel
    omega_max: float
    _matrix_index: dict[str, int] = field(init=False, repr=False, compare=False)
    _param_index: dict[str, NDArray[np.intp]] = field(init=False, repr=False, compare=False)
    cache: dict[str, object] = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        names = [m.name for m in self.matrices]
        if len(set(names)) != len(names):
            raise ModelError(f"matrix names must be unique, got {names}")
        object.__setattr__(self, "_matrix_index", {n: i for i, n in enumerate(names)})
        # derived constants of solvers (e.g. the modal FRF kernel), built on first use; a new model starts empty
        object.__setattr__(self, "cache", {})
        object.__setattr__(self, "_param_index", {m.name: self.parameters.indices(m.parameters) for m in self.matrices})
        term_names = [t.name for t in self.terms]
        if len(set(term_names)) != len(term_names):
            raise ModelError(f"term names must be unique, got {term_names}")
        for t in self.terms:
            if t.matrix not in self._matrix_index:
                raise ModelError(f"term {t.name!r} scales unknown matrix {t.matrix!r}")
            self.parameters.indices(t.parameters)
        if "M" not in self._matrix_index:
            raise ModelError("the model needs a mass matrix 'M'")

    # ------------------------------------------------------------------ matrices
    @property
    def n_dof(self) -> int:
        """Number of dofs (18)."""
        return int(self.input_vector.shape[0])

    @property
    def n_out(self) -> int:
        """Number of outputs (28)."""
        return int(self.output_map.shape[0])

    def matrix_spec(self, name: str) -> LinearMatrix:
        """The :class:`LinearMatrix` called ``name``."""
        try:
            return self.matrices[self._matrix_index[name]]
        except KeyError:
            raise ModelError(f"unknown matrix {name!r}; known: {list(self._matrix_index)}") from None

    def matrix(self, name: str, theta: ArrayLike) -> NDArray[np.float64]:
        """Matrix ``name`` for a parameter vector (n,) or batch (n_batch, n)."""
        t = self.parameters.check(theta)
        return self.matrix_spec(name).evaluate(t[..., self._param_index[name]])

    def matrix_weights(self, name: str, theta: ArrayLike) -> NDArray[np.float64]:
        """Rank-one weights ``w_i`` of a factored matrix (see :class:`LinearMatrix`)."""
        spec = self.matrix_spec(name)
        if spec.weights is None:
            raise ModelError(f"matrix {name!r} is not factored")
        t = self.parameters.check(theta)
        return t[..., self._param_index[name]] @ spec.weights

    def system_matrices(self, theta: ArrayLike) -> SystemMatrices:
        """``M``, grounded ``K`` and ``C`` of one parameter vector."""
        t = self.parameters.check(theta)
        if t.ndim != 1:
            raise ParameterError(f"system_matrices takes one vector, got shape {t.shape}")
        return SystemMatrices(M=self.matrix("M", t), K=self.matrix("K", t), C=self.matrix("C", t))

    def matrix_derivative(self, name: str, parameter: str) -> NDArray[np.float64]:
        """``d A_name / d parameter`` (n_dof, n_dof); zero if the matrix does not depend on it."""
        spec = self.matrix_spec(name)
        if parameter in spec.parameters:
            return spec.basis[spec.parameters.index(parameter)]
        self.parameters.index(parameter)
        return np.zeros((self.n_dof, self.n_dof))

    def law_values(self, theta: NDArray[np.float64]) -> dict[str, float | NDArray[np.float64]]:
        """Values of the terms' own parameters; (n_batch, 1) arrays for a batch."""
        out: dict[str, float | NDArray[np.float64]] = {}
        for t in self.terms:
            for p in t.parameters:
                v = theta[..., self.parameters.index(p)]
                out[p] = float(v) if theta.ndim == 1 else v[:, None]
        return out

    def law_scalars(self, theta: NDArray[np.float64]) -> dict[str, float]:
        """Values of the terms' own parameters for one parameter vector."""
        return {p: float(theta[self.parameters.index(p)]) for t in self.terms for p in t.parameters}

    @property
    def polynomial(self) -> bool:
        """Whether every term is polynomial in ``s`` (then Eq. 1 has exact poles)."""
        law = self.law_scalars(self.parameters.nominal)
        return all(t.polynomial(law) is not None for t in self.terms)

    # ------------------------------------------------------------------ variants
    def with_terms(
        self, *terms: Term, matrices: Sequence[LinearMatrix] = (), parameters: ParameterSpace | None = None
    ) -> PelvisModel:
        """A new model with added terms (and the matrices and parameters they need).

        The existing terms are kept unchanged; this is how candidate physics
        (added masses, supports, other frequency laws) enter the model.
        """
        return replace(
            self,
            terms=self.terms + tuple(terms),
            matrices=self.matrices + tuple(matrices),
            parameters=self.parameters if parameters is None else parameters,
        )

    def with_nominal(self, theta: ArrayLike) -> PelvisModel:
        """The same model with other nominal parameter values."""
        t = self.parameters.check(theta)
        return replace(self, parameters=ParameterSpace(self.parameters.names, self.parameters.kinds, t))

    def matrix_index(self, name: str) -> NDArray[np.intp]:
        """Positions in the parameter vector of the parameters of matrix ``name``."""
        self.matrix_spec(name)
        return self._param_index[name]


def _spring_vectors(spec: ModelSpec) -> list[tuple[str, NDArray[np.float64]]]:
    g = spec.geometry
    cg = _centres(spec)
    out = []
    for side, body in (("L", "ilium_L"), ("R", "ilium_R")):
        for lig, short in LIGAMENTS.items():
            a, b = g.springs[lig]
            if side == "R":
                a, b = mirror(a), mirror(b)
            n = (a - b) / np.linalg.norm(a - b)
            out.append(
                (f"k_{short}_{side}", projection(body, a, n, cg[body]) - projection("sacrum", b, n, cg["sacrum"]))
            )
    for lig, short in SYMPHYSIS_LIGAMENTS.items():
        a, b = g.symphysis_springs[lig]
        n = (a - b) / np.linalg.norm(a - b)
        out.append(
            (f"k_{short}", projection("ilium_L", a, n, cg["ilium_L"]) - projection("ilium_R", b, n, cg["ilium_R"]))
        )
    return out


def _centres(spec: ModelSpec) -> dict[str, NDArray[np.float64]]:
    g = spec.geometry
    return {"ilium_L": g.cg_ilium, "ilium_R": mirror(g.cg_ilium), "sacrum": g.cg_sacrum}


def _dashpot_vectors(spec: ModelSpec) -> list[tuple[str, NDArray[np.float64]]]:
    g = spec.geometry
    cg = _centres(spec)
    out = []
    for side, body in (("L", "ilium_L"), ("R", "ilium_R")):
        for d in g.dashpots_sacroiliac:
            p, n = (d.point, d.direction) if side == "L" else (mirror(d.point), mirror(d.direction))
            out.append((f"c_s_{side}", projection(body, p, n, cg[body]) - projection("sacrum", p, n, cg["sacrum"])))
    for d in g.dashpots_symphysis:
        out.append(
            (
                "c_p",
                projection("ilium_L", d.point, d.direction, cg["ilium_L"])
                - projection("ilium_R", d.point, d.direction, cg["ilium_R"]),
            )
        )
    return out


def _channels(spec: ModelSpec) -> tuple[tuple[Channel, ...], Channel]:
    g = spec.geometry
    axes = np.eye(3)
    out: list[Channel] = []
    node = 0
    for body, pts in (
        ("ilium_L", g.measurement_ilium),
        ("ilium_R", mirror(g.measurement_ilium)),
        ("sacrum", g.measurement_sacrum),
    ):
        for i, p in enumerate(pts):
            node += 1
            for axis, n in zip("xyz", axes, strict=True):
                out.append(Channel(f"{body}.p{i + 1}.{axis}", body, p, n, node))
    drive = Channel("drive", "ilium_L", g.drive_point, g.drive_direction, node + 1)
    return (*out, drive), drive


def build_model(spec: ModelSpec | None = None) -> PelvisModel:
    """Assemble the pelvis model of a model file.

    Parameters
    ----------
    spec : ModelSpec, optional
        Default: the embedded model (:func:`~bayespelvis.model.spec.load_model`).

    Returns
    -------
    PelvisModel
        With the 20 parameters of ``PAPER_PARAMETERS_20`` and the five terms of Eq. 1.
    """
    spec = load_model() if spec is None else spec
    g = spec.geometry
    space = ParameterSpace(
        names=tuple(p.name for p in spec.parameters),
        kinds=tuple(p.kind for p in spec.parameters),
        nominal=np.array([p.value for p in spec.parameters]),
    )
    cg = _centres(spec)

    # mass: one diagonal pattern per body
    mass_basis = np.zeros((3, N_DOF, N_DOF))
    for k, (body, gyr) in enumerate(
        (("ilium_L", g.gyration_ilium), ("ilium_R", g.gyration_ilium), ("sacrum", g.gyration_sacrum))
    ):
        s = 6 * BODIES.index(body)
        mass_basis[k, s : s + 6, s : s + 6] = np.diag(np.r_[1.0, 1.0, 1.0, gyr**2])
    mass = LinearMatrix("M", ("m_ili_L", "m_ili_R", "m_sac"), mass_basis)

    # stiffness: k g g^T per spring, grounded on the sacrum diagonal
    springs = _spring_vectors(spec)
    sac = np.arange(12, 18)
    k_basis = np.array([np.outer(v, v) for _, v in springs])
    k_basis[:, sac, sac] *= spec.grounding_factor
    stiffness = LinearMatrix("K", tuple(n for n, _ in springs), k_basis)

    # damping: sum of rank-one dashpots, one parameter per group
    dashpots = _dashpot_vectors(spec)
    groups = ("c_s_L", "c_s_R", "c_p")
    factors = np.array([v for _, v in dashpots])
    weights = np.array([[1.0 if n == grp else 0.0 for n, _ in dashpots] for grp in groups])
    c_basis = np.einsum("pi,ij,ik->pjk", weights, factors, factors)
    damping = LinearMatrix("C", groups, c_basis, factors=factors, weights=weights)

    outputs, drive = _channels(spec)
    output_map = np.array([projection(c.body, c.point, c.direction, cg[c.body]) for c in outputs])
    input_vector = projection(drive.body, drive.point, drive.direction, cg[drive.body])
    omega_max = 2.0 * np.pi * spec.f_max_hz
    return PelvisModel(
        spec=spec,
        parameters=space,
        matrices=(mass, stiffness, damping),
        terms=paper_terms(omega_max),
        output_map=output_map,
        input_vector=input_vector,
        outputs=outputs,
        drive=drive,
        omega_max=omega_max,
    )


def default_model() -> PelvisModel:
    """The model of the embedded default file ``models/pelvis.toml``."""
    return build_model(load_model())
