"""The assembled model: a family's structure, the file's terms, output laws, parameters and versions.

:func:`build_model` runs the path of a model file: the family
(:mod:`bayespelvis.model.families`) turns ``[geometry]`` into linear matrices
``M, K, C``, output channels and an input vector (:mod:`bayespelvis.model.structure`);
the ``[[terms]]`` (:mod:`bayespelvis.model.terms`) add their parts to the
matrices (point masses, supports) or a frequency law on a matrix (Eq. 1 and
the others); the ``[[output_laws]]`` (:mod:`bayespelvis.model.outputs`) act
after ``H = T Z^-1 b``. :class:`PelvisModel` holds the result; every solver
takes it (the name is historical: it holds any family's model).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np
from numpy.typing import ArrayLike, NDArray

from bayespelvis.errors import ModelError, ParameterError
from bayespelvis.model.families import get_family
from bayespelvis.model.outputs import OutputLaw, build_output_laws
from bayespelvis.model.parameters import ParameterSpace
from bayespelvis.model.spec import ModelSpec, load_model
from bayespelvis.model.structure import Channel, LinearMatrix
from bayespelvis.model.terms import ModalDamping, Term, build_terms

__all__ = [
    "Channel",
    "LinearMatrix",
    "PelvisModel",
    "SystemMatrices",
    "build_model",
    "default_model",
]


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
    """An assembled model: parameter space, linear matrices, terms, output laws, outputs, versions.

    Build it with :func:`build_model` (or :func:`default_model`). Parameter
    vectors are full vectors over :attr:`parameters` (the file's parameters, in its order).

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
    output_laws : tuple of OutputLaw
        Effects after ``T Z^-1 b`` (delay, channel gains); empty for the paper's model.
    modal_damping : ModalDamping or None
        Damping ratios of the undamped modes (``law = "modal_damping"``); None without.
    versions : dict of str to tuple of str
        Named free-parameter sets of the file (``A``, ``B`` for the paper).
    default_version : str
    dof_labels : tuple of str
    measurement_points : tuple of str
        Named points that carry the measurement channels (``"sacrum.p1"`` ...), for terms attached at them.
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
    output_laws: tuple[OutputLaw, ...] = ()
    modal_damping: ModalDamping | None = None
    versions: dict[str, tuple[str, ...]] = field(default_factory=dict)
    default_version: str = ""
    dof_labels: tuple[str, ...] = ()
    measurement_points: tuple[str, ...] = ()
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
        for law in self.output_laws:
            self.parameters.indices(law.parameters)
        if self.modal_damping is not None:
            self.parameters.indices(self.modal_damping.parameters)
        if "M" not in self._matrix_index:
            raise ModelError("the model needs a mass matrix 'M'")
        if not self.versions:
            object.__setattr__(self, "versions", {"all": self.parameters.names})
        for free in self.versions.values():
            self.parameters.indices(free)
        if self.default_version not in self.versions:
            object.__setattr__(self, "default_version", next(reversed(self.versions)))

    # ------------------------------------------------------------------ matrices
    @property
    def n_dof(self) -> int:
        """Number of dofs (18 for the pelvis)."""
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

    def _named_values(self, names: Sequence[str], theta: NDArray[np.float64]) -> dict[str, float | NDArray[np.float64]]:
        out: dict[str, float | NDArray[np.float64]] = {}
        for p in names:
            v = theta[..., self.parameters.index(p)]
            out[p] = float(v) if theta.ndim == 1 else v[:, None]
        return out

    def law_values(self, theta: NDArray[np.float64]) -> dict[str, float | NDArray[np.float64]]:
        """Values of the terms' own parameters; (n_batch, 1) arrays for a batch."""
        return self._named_values([p for t in self.terms for p in t.parameters], theta)

    def law_scalars(self, theta: NDArray[np.float64]) -> dict[str, float]:
        """Values of the terms' own parameters for one parameter vector."""
        return {p: float(theta[self.parameters.index(p)]) for t in self.terms for p in t.parameters}

    def output_law_values(self, theta: NDArray[np.float64]) -> dict[str, float | NDArray[np.float64]]:
        """Values of the output laws' parameters; (n_batch, 1) arrays for a batch."""
        return self._named_values([p for law in self.output_laws for p in law.parameters], theta)

    # ------------------------------------------------------------------ versions
    def free_parameters(self, version: str | Sequence[str] | None = None) -> tuple[str, ...]:
        """The free parameter names of a version of the file, or of an explicit list.

        Parameters
        ----------
        version : str or sequence of str, optional
            A version name of the file (default :attr:`default_version`), or names.

        Raises
        ------
        ParameterError
            If the version is not in the file, the list is empty, or a name is unknown or repeated.
        """
        if version is None:
            return self.versions[self.default_version]
        if isinstance(version, str):
            if version in self.versions:
                return self.versions[version]
            folded = [v for v in self.versions if v.lower() == version.strip().lower()]
            if len(folded) == 1:
                return self.versions[folded[0]]
            raise ParameterError(f"version {version!r} is not in the model file; its versions: {list(self.versions)}")
        names = tuple(version)
        if not names:
            raise ParameterError("the list of free parameters is empty")
        if len(set(names)) != len(names):
            raise ParameterError(f"free parameters listed twice: {sorted({n for n in names if names.count(n) > 1})}")
        self.parameters.indices(names)
        return names

    @property
    def polynomial(self) -> bool:
        """Whether every term is polynomial in ``s`` (then Eq. 1 has exact poles; output laws do not matter)."""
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

    def matrix_index(self, name: str) -> NDArray[np.intp]:
        """Positions in the parameter vector of the parameters of matrix ``name``."""
        self.matrix_spec(name)
        return self._param_index[name]


def build_model(spec: ModelSpec | None = None) -> PelvisModel:
    """Assemble the model of a model file.

    Parameters
    ----------
    spec : ModelSpec, optional
        Default: the embedded model (:func:`~bayespelvis.model.spec.load_model`).

    Returns
    -------
    PelvisModel

    Raises
    ------
    ModelError
        If a term or output law refers to a point, direction or channel the structure does not have.
    """
    spec = load_model() if spec is None else spec
    try:
        structure = get_family(spec.family).assemble(spec)
        terms, matrices, modal = build_terms(spec.terms, structure, 2.0 * np.pi * spec.f_max_hz)
        output_laws = build_output_laws(spec.output_laws, structure.outputs)
    except ModelError as exc:  # a term's point, direction or channel: named in the file it was read from
        name = Path(spec.path).name if spec.path else ""
        if not name or str(exc).startswith(f"{name}: "):
            raise
        raise ModelError(f"{name}: {exc}") from None
    omega_max = 2.0 * np.pi * spec.f_max_hz
    space = ParameterSpace(
        names=tuple(p.name for p in spec.parameters),
        kinds=tuple(p.kind for p in spec.parameters),
        nominal=np.array([p.value for p in spec.parameters]),
        unit_labels=tuple(p.unit for p in spec.parameters),
    )
    return PelvisModel(
        spec=spec,
        parameters=space,
        matrices=matrices,
        terms=terms,
        modal_damping=modal,
        output_map=structure.output_map,
        input_vector=structure.input_vector,
        outputs=structure.outputs,
        drive=structure.drive,
        omega_max=omega_max,
        output_laws=output_laws,
        versions={v.name: v.free for v in spec.versions},
        default_version=spec.default_version,
        dof_labels=structure.dof_labels,
        measurement_points=structure.measurement_points,
    )


def default_model() -> PelvisModel:
    """The model of the embedded default file ``models/pelvis.toml``."""
    return build_model(load_model())
