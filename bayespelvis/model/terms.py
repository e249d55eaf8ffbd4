"""Named terms of the dynamic stiffness ``Z(omega) = sum_t c_t(omega) A_t`` (Eq. 1).

Each term multiplies one of the model's assembled matrices (``"M"``, ``"K"``,
``"C"``, or a matrix a later term adds) by a scalar frequency law ``c_t(omega)``
that may depend on its own parameters (``f_k``, ``f_c``). The paper's Eq. 1
reads, with Eqs. 2-3,

==========================  =======  ==================================  =========
term                        matrix   coefficient ``c_t(omega)``          in ``s``
==========================  =======  ==================================  =========
:class:`Inertia`            M        ``-omega^2``                        ``s^2``
:class:`Elastic`            K        ``1``                               ``1``
:class:`FrequencyStiffness` K        ``f_k omega / (4 omega_max)``       ``-j f_k s / (4 omega_max)``
:class:`Viscous`            C        ``j omega``                         ``s``
:class:`Hysteretic`         C        ``j f_c omega_max / 4``             constant
==========================  =======  ==================================  =========

A term gives its coefficient and derivatives on a frequency grid, its
polynomial in ``s = j omega`` when it has one (then Eq. 1 is the constant
quadratic ``Q2 s^2 + Q1 s + Q0`` and has exact poles), and its *frozen* form
used by the fixed-point eigen-solver of Eqs. 9-10: at a frozen frequency
``omega_r``, a term contributes ``q0 + q1 lambda + q2 lambda^2`` with real
``q``; the rule of Eqs. 9-10 is ``q0 = Re c_t(omega_r)`` (stiffness-like) and
``q1 = Im c_t(omega_r) / omega_r`` (viscous-equivalent), except for inertia,
which is ``lambda^2``.

A new physical effect (an added sensor mass, a support stiffness, another
frequency law) is a new :class:`Term` added to the model; the other terms do
not change.
"""

from __future__ import annotations

import itertools
from abc import ABC, abstractmethod
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any, ClassVar

import numpy as np
from numpy.typing import NDArray

from bayespelvis.errors import ModelError
from bayespelvis.model.spec import LawSpec, _direction, _get, _string
from bayespelvis.model.structure import LinearMatrix, Structure

__all__ = [
    "LAWS",
    "Contribution",
    "Elastic",
    "FrequencyStiffness",
    "Hysteretic",
    "Inertia",
    "LossFactor",
    "ModalDamping",
    "PowerLawStiffness",
    "Resonator",
    "Term",
    "Viscous",
    "build_terms",
]

FloatOrArray = float | NDArray[np.float64]


class Term(ABC):
    """One additive term ``c(omega) A`` of the dynamic stiffness.

    Attributes
    ----------
    name : str
        Unique name of the term in a model.
    matrix : str
        Name of the assembled matrix the term scales.
    parameters : tuple of str
        Names of the law's own parameters (e.g. ``("f_k",)``); the matrix's
        parameters are not listed here.
    """

    name: str
    matrix: str
    parameters: tuple[str, ...]
    #: Whether :meth:`coefficient` is affine in the law's own parameters,
    #: ``c(omega; q) = c(omega; 0) + sum_p q_p dc/dq_p(omega)``; solvers on a fixed
    #: grid then precompute it (``bayespelvis.frf.modal_route``). A term without
    #: parameters is constant, whatever this says.
    affine: ClassVar[bool] = False

    @abstractmethod
    def coefficient(self, omega: NDArray[np.float64], law: Mapping[str, FloatOrArray]) -> NDArray[np.complex128]:
        """Coefficient ``c(omega)``.

        Parameters
        ----------
        omega : (n_freq,) ndarray, rad/s
        law : mapping of str to float or (n_batch, 1) ndarray
            Values of :attr:`parameters`; arrays broadcast against ``omega``.

        Returns
        -------
        (n_freq,) or (n_batch, n_freq) complex ndarray
        """

    @abstractmethod
    def coefficient_derivative(
        self, omega: NDArray[np.float64], law: Mapping[str, FloatOrArray], name: str
    ) -> NDArray[np.complex128]:
        """``d c(omega) / d law[name]``, same shape as :meth:`coefficient`."""

    def polynomial(self, law: Mapping[str, float]) -> tuple[complex, complex, complex] | None:
        """Coefficients ``(p0, p1, p2)`` with ``c = p0 + p1 s + p2 s^2`` at ``s = j omega``.

        ``None`` if the law is not a polynomial of degree <= 2 in ``s``.
        """
        return None

    def frozen(self, omega_r: NDArray[np.float64], law: Mapping[str, float]) -> NDArray[np.float64]:
        """Real coefficients ``(q0, q1, q2)`` of the term frozen at ``omega_r`` (Eqs. 9-10).

        Parameters
        ----------
        omega_r : (k,) ndarray, rad/s
            Frozen frequencies (one per mode), > 0.
        law : mapping of str to float

        Returns
        -------
        (k, 3) ndarray
            The default rule: ``q0 = Re c(omega_r)``, ``q1 = Im c(omega_r) / omega_r``, ``q2 = 0``.
        """
        c = np.asarray(self.coefficient(omega_r, law))
        return np.stack([c.real, c.imag / omega_r, np.zeros_like(omega_r)], axis=-1)


@dataclass(frozen=True)
class Inertia(Term):
    """Inertia ``-omega^2 M``."""

    name: str = "inertia"
    matrix: str = "M"
    parameters: tuple[str, ...] = ()

    def coefficient(self, omega: NDArray[np.float64], law: Mapping[str, FloatOrArray]) -> NDArray[np.complex128]:
        return np.asarray(-(omega**2), dtype=complex)

    def coefficient_derivative(
        self, omega: NDArray[np.float64], law: Mapping[str, FloatOrArray], name: str
    ) -> NDArray[np.complex128]:
        raise KeyError(name)

    def polynomial(self, law: Mapping[str, float]) -> tuple[complex, complex, complex]:
        return (0j, 0j, 1 + 0j)

    def frozen(self, omega_r: NDArray[np.float64], law: Mapping[str, float]) -> NDArray[np.float64]:
        out = np.zeros((np.size(omega_r), 3))
        out[:, 2] = 1.0
        return out


@dataclass(frozen=True)
class Elastic(Term):
    """Constant stiffness ``K`` (the grounded stiffness matrix of Section 4.1)."""

    name: str = "elastic"
    matrix: str = "K"
    parameters: tuple[str, ...] = ()

    def coefficient(self, omega: NDArray[np.float64], law: Mapping[str, FloatOrArray]) -> NDArray[np.complex128]:
        return np.ones_like(omega, dtype=complex)

    def coefficient_derivative(
        self, omega: NDArray[np.float64], law: Mapping[str, FloatOrArray], name: str
    ) -> NDArray[np.complex128]:
        raise KeyError(name)

    def polynomial(self, law: Mapping[str, float]) -> tuple[complex, complex, complex]:
        return (1 + 0j, 0j, 0j)


@dataclass(frozen=True)
class FrequencyStiffness(Term):
    """Linear frequency-dependent stiffness ``omega K'``, ``K' = f_k K / (4 omega_max)`` (Eq. 3).

    Parameters
    ----------
    parameter : str
        Name of the factor (the paper's ``f_k``).
    omega_max : float, rad/s
        Maximal frequency of the range of interest.
    """

    parameter: str
    omega_max: float = 2 * np.pi * 550.0
    name: str = "frequency_stiffness"
    matrix: str = "K"
    affine: ClassVar[bool] = True

    @property
    def parameters(self) -> tuple[str, ...]:  # type: ignore[override]
        return (self.parameter,)

    def coefficient(self, omega: NDArray[np.float64], law: Mapping[str, FloatOrArray]) -> NDArray[np.complex128]:
        return np.asarray(law[self.parameter] * omega / (4.0 * self.omega_max), dtype=complex)

    def coefficient_derivative(
        self, omega: NDArray[np.float64], law: Mapping[str, FloatOrArray], name: str
    ) -> NDArray[np.complex128]:
        if name != self.parameter:
            raise KeyError(name)
        return np.asarray(omega / (4.0 * self.omega_max), dtype=complex)

    def polynomial(self, law: Mapping[str, float]) -> tuple[complex, complex, complex]:
        return (0j, -1j * float(law[self.parameter]) / (4.0 * self.omega_max), 0j)


@dataclass(frozen=True)
class Viscous(Term):
    """Viscous damping ``j omega C``."""

    name: str = "viscous"
    matrix: str = "C"
    parameters: tuple[str, ...] = ()

    def coefficient(self, omega: NDArray[np.float64], law: Mapping[str, FloatOrArray]) -> NDArray[np.complex128]:
        return np.asarray(1j * omega)

    def coefficient_derivative(
        self, omega: NDArray[np.float64], law: Mapping[str, FloatOrArray], name: str
    ) -> NDArray[np.complex128]:
        raise KeyError(name)

    def polynomial(self, law: Mapping[str, float]) -> tuple[complex, complex, complex]:
        return (0j, 1 + 0j, 0j)


@dataclass(frozen=True)
class Hysteretic(Term):
    """Hysteretic damping ``j D``, ``D = f_c C omega_max / 4`` (Eq. 2).

    Parameters
    ----------
    parameter : str
        Name of the factor (the paper's ``f_c``).
    omega_max : float, rad/s
        Maximal frequency of the range of interest.
    """

    parameter: str
    omega_max: float = 2 * np.pi * 550.0
    name: str = "hysteretic"
    matrix: str = "C"
    affine: ClassVar[bool] = True

    @property
    def parameters(self) -> tuple[str, ...]:  # type: ignore[override]
        return (self.parameter,)

    def coefficient(self, omega: NDArray[np.float64], law: Mapping[str, FloatOrArray]) -> NDArray[np.complex128]:
        return np.asarray(1j * (law[self.parameter] * self.omega_max / 4.0) * np.ones_like(omega))

    def coefficient_derivative(
        self, omega: NDArray[np.float64], law: Mapping[str, FloatOrArray], name: str
    ) -> NDArray[np.complex128]:
        if name != self.parameter:
            raise KeyError(name)
        return 1j * (self.omega_max / 4.0) * np.ones_like(omega, dtype=complex)

    def polynomial(self, law: Mapping[str, float]) -> tuple[complex, complex, complex]:
        return (1j * float(law[self.parameter]) * self.omega_max / 4.0, 0j, 0j)


@dataclass(frozen=True)
class LossFactor(Term):
    """Structural damping as a loss factor on a matrix, ``j eta A`` (``A = K`` by default).

    Parameters
    ----------
    parameter : str
        Name of ``eta`` (dimensionless, >= 0).
    matrix : str
        The matrix it multiplies (``"K"``).
    """

    parameter: str
    name: str = "loss_factor"
    matrix: str = "K"
    affine: ClassVar[bool] = True

    @property
    def parameters(self) -> tuple[str, ...]:  # type: ignore[override]
        return (self.parameter,)

    def coefficient(self, omega: NDArray[np.float64], law: Mapping[str, FloatOrArray]) -> NDArray[np.complex128]:
        return np.asarray(1j * law[self.parameter] * np.ones_like(omega))

    def coefficient_derivative(
        self, omega: NDArray[np.float64], law: Mapping[str, FloatOrArray], name: str
    ) -> NDArray[np.complex128]:
        if name != self.parameter:
            raise KeyError(name)
        return 1j * np.ones_like(omega, dtype=complex)

    def polynomial(self, law: Mapping[str, float]) -> tuple[complex, complex, complex]:
        return (1j * float(law[self.parameter]), 0j, 0j)


@dataclass(frozen=True)
class PowerLawStiffness(Term):
    """Frequency-dependent stiffness with a power law, ``g (omega / omega_max)^a K``.

    ``a = 1`` with ``g = f_k / 4`` is the paper's linear law (Eq. 3); other
    exponents describe the weaker (``a < 1``) or stronger growth of soft
    tissue. Affine in ``g``, not in ``a``; no polynomial in ``s`` unless ``a``
    is 0 (then no exact poles: the FRFs take the modal or direct route).

    Parameters
    ----------
    coefficient_parameter, exponent_parameter : str
        Names of ``g`` and ``a`` (dimensionless).
    omega_max : float, rad/s
    """

    coefficient_parameter: str
    exponent_parameter: str
    omega_max: float = 2 * np.pi * 550.0
    name: str = "power_law_stiffness"
    matrix: str = "K"

    @property
    def parameters(self) -> tuple[str, ...]:  # type: ignore[override]
        return (self.coefficient_parameter, self.exponent_parameter)

    def _ratio_power(self, omega: NDArray[np.float64], a: FloatOrArray) -> NDArray[np.float64]:
        return np.asarray(np.power(omega / self.omega_max, a))

    def coefficient(self, omega: NDArray[np.float64], law: Mapping[str, FloatOrArray]) -> NDArray[np.complex128]:
        g, a = law[self.coefficient_parameter], law[self.exponent_parameter]
        return np.asarray(g * self._ratio_power(omega, a), dtype=complex)

    def coefficient_derivative(
        self, omega: NDArray[np.float64], law: Mapping[str, FloatOrArray], name: str
    ) -> NDArray[np.complex128]:
        g, a = law[self.coefficient_parameter], law[self.exponent_parameter]
        pw = self._ratio_power(omega, a)
        if name == self.coefficient_parameter:
            return np.asarray(pw, dtype=complex)
        if name == self.exponent_parameter:
            with np.errstate(divide="ignore", invalid="ignore"):
                d = g * pw * np.log(omega / self.omega_max)
            return np.asarray(np.where(omega > 0, d, 0.0), dtype=complex)  # omega^a ln(omega) -> 0 at 0 for a > 0
        raise KeyError(name)

    def polynomial(self, law: Mapping[str, float]) -> tuple[complex, complex, complex] | None:
        if float(law[self.exponent_parameter]) == 0.0:
            return (complex(law[self.coefficient_parameter]), 0j, 0j)
        return None


@dataclass(frozen=True)
class Resonator(Term):
    """An attached mass on a spring-dashpot, condensed onto the structure: ``c(omega) g g^T``.

    A mass ``m`` tuned to ``omega_r = 2 pi f_r`` with damping ratio ``zeta``
    (``k = m omega_r^2``, ``c = 2 zeta m omega_r``), hung from a point (or between
    two points); eliminating its dof leaves the dynamic stiffness

        c(omega) = -omega^2 m q / (q - omega^2),   q = omega_r^2 + 2 j zeta omega_r omega,

    on the rank-one matrix ``g g^T`` of the attachment (``g`` the relative
    displacement along the resonator's direction). The law is rational, not a
    polynomial in ``s``: no exact poles (use the direct or modal FRF route); the
    fixed point freezes it like any other law (Eqs. 9-10), and does not show the
    resonator's own mode.

    Parameters
    ----------
    mass_parameter, frequency_parameter, damping_parameter : str
        Names of ``m`` (kg), ``f_r`` (Hz) and ``zeta`` (dimensionless).
    matrix : str
        The name of its rank-one matrix.
    """

    mass_parameter: str
    frequency_parameter: str
    damping_parameter: str
    matrix: str
    name: str = "resonator"

    @property
    def parameters(self) -> tuple[str, ...]:  # type: ignore[override]
        return (self.mass_parameter, self.frequency_parameter, self.damping_parameter)

    def _parts(self, omega: NDArray[np.float64], law: Mapping[str, FloatOrArray]) -> tuple[Any, Any, Any, Any]:
        m = law[self.mass_parameter]
        wr = 2.0 * np.pi * law[self.frequency_parameter]
        z = law[self.damping_parameter]
        q = wr**2 + 2j * z * wr * omega
        return m, wr, z, q

    def coefficient(self, omega: NDArray[np.float64], law: Mapping[str, FloatOrArray]) -> NDArray[np.complex128]:
        m, _, _, q = self._parts(omega, law)
        return np.asarray(-(omega**2) * m * q / (q - omega**2))

    def coefficient_derivative(
        self, omega: NDArray[np.float64], law: Mapping[str, FloatOrArray], name: str
    ) -> NDArray[np.complex128]:
        m, wr, z, q = self._parts(omega, law)
        if name == self.mass_parameter:
            return np.asarray(-(omega**2) * q / (q - omega**2))
        dphi_dq = omega**4 / (q - omega**2) ** 2
        if name == self.frequency_parameter:
            return np.asarray(m * dphi_dq * (2.0 * wr + 2j * z * omega) * 2.0 * np.pi)
        if name == self.damping_parameter:
            return np.asarray(m * dphi_dq * 2j * wr * omega)
        raise KeyError(name)


# --------------------------------------------------------------------------- the registry of [[terms]] laws


@dataclass(frozen=True)
class Contribution:
    """A part a term adds to a linear matrix: ``theta_parameter part`` (or a new matrix ``part``).

    Attributes
    ----------
    matrix : str
        ``"M"``, ``"K"``, ``"C"``, or the name of a new constant matrix.
    parameter : str or None
        The parameter that scales ``part``; None for a new constant matrix.
    part : (n_dof, n_dof) ndarray
    """

    matrix: str
    parameter: str | None
    part: NDArray[np.float64]


_ALL_MODES = 1 << 30  # the stop of a range without ``modes``: every mode


def _span(start: int, stop: int) -> str:
    return f"{start + 1}-{'last' if stop >= _ALL_MODES else stop}"


@dataclass(frozen=True)
class ModalDamping:
    """Damping ratios of the undamped modes (modal damping): ``C_m = M Phi diag(2 zeta_i omega_i) Phi^T M``.

    Not a term ``c(omega) A`` of a fixed matrix: ``C_m`` follows the modes of the
    current ``K`` and ``M`` (``K phi_i = omega_i^2 M phi_i``, ``Phi^T M Phi = I``), so
    that ``Phi^T C_m Phi = diag(2 zeta_i omega_i)``: mode ``i`` alone has damping ratio
    ``zeta_i`` when no other damping acts (the modes of ``K`` and ``M`` as assembled, before any
    frequency law or loss factor scales ``K``). It enters ``Z`` as ``j omega C_m`` (a
    viscous matrix; exact poles and the fixed-point solver see it as one). The
    mathematics is in :mod:`bayespelvis.frf.modal_damping`.

    Attributes
    ----------
    parameters : tuple of str
        One damping-ratio parameter per entry.
    modes : tuple of (int, int)
        Per entry, the modes it damps: ``start <= i < stop`` counted from 0 in
        ascending order of ``omega_i`` (rigid-body and suspension modes included);
        ``stop`` beyond the number of dofs means "up to the last mode".
    names : tuple of str
        The entries' names in the file.
    """

    parameters: tuple[str, ...]
    modes: tuple[tuple[int, int], ...]
    names: tuple[str, ...] = ()

    def __post_init__(self) -> None:
        if len(self.modes) != len(self.parameters):
            raise ModelError(f"modal damping: {len(self.modes)} mode ranges for {len(self.parameters)} parameters")
        spans = sorted(self.modes)
        for (a0, b0), (a1, b1) in itertools.pairwise(spans):
            if a1 < b0:
                raise ModelError(f"modal damping: mode ranges {_span(a0, b0)} and {_span(a1, b1)} overlap")

    def merged(self, other: ModalDamping) -> ModalDamping:
        """Both sets of entries (ranges must not overlap)."""
        return ModalDamping(self.parameters + other.parameters, self.modes + other.modes, self.names + other.names)


@dataclass(frozen=True)
class _Built:
    term: Term | None
    contributions: tuple[Contribution, ...] = ()
    modal: ModalDamping | None = None


class _Law:
    """Registry entry: which keys of a ``[[terms]]`` table name parameters, and how to build it."""

    parameter_keys: ClassVar[tuple[str, ...]] = ()
    parameter_kinds: ClassVar[dict[str, tuple[str, ...]]] = {}
    other_keys: ClassVar[tuple[str, ...]] = ()

    @staticmethod
    def build(spec: LawSpec, structure: Structure, omega_max: float) -> _Built:  # pragma: no cover - abstract
        raise NotImplementedError


def _name(spec: LawSpec) -> str:
    return str(spec.table.get("name", spec.law))


class _ConstantLaw(_Law):
    """A term without parameters of its own (inertia, elastic, viscous)."""

    term: ClassVar[type[Term]]

    @classmethod
    def build(cls, spec: LawSpec, structure: Structure, omega_max: float) -> _Built:
        return _Built(cls.term(name=_name(spec)))  # type: ignore[call-arg]


class _InertiaLaw(_ConstantLaw):
    term = Inertia


class _ElasticLaw(_ConstantLaw):
    term = Elastic


class _ViscousLaw(_ConstantLaw):
    term = Viscous


class _FactorLaw(_Law):
    """A term with one dimensionless factor and ``omega_max`` (the paper's Eqs. 2-3)."""

    term: ClassVar[type[Term]]
    parameter_keys = ("parameter",)
    parameter_kinds: ClassVar[dict[str, tuple[str, ...]]] = {"parameter": ("factor",)}

    @classmethod
    def build(cls, spec: LawSpec, structure: Structure, omega_max: float) -> _Built:
        return _Built(cls.term(spec.table["parameter"], omega_max=omega_max, name=_name(spec)))  # type: ignore[call-arg]


class _FrequencyStiffnessLaw(_FactorLaw):
    term = FrequencyStiffness


class _HystereticLaw(_FactorLaw):
    term = Hysteretic


class _LossFactorLaw(_Law):
    parameter_keys = ("parameter",)
    parameter_kinds: ClassVar[dict[str, tuple[str, ...]]] = {"parameter": ("factor",)}
    other_keys = ("matrix",)

    @staticmethod
    def build(spec: LawSpec, structure: Structure, omega_max: float) -> _Built:
        matrix = _string(spec.table.get("matrix", "K"), f"{spec.path}.matrix")
        if matrix not in ("K", "C"):
            raise ModelError(f"{spec.path}.matrix: a loss factor multiplies 'K' (or 'C'), got {matrix!r}")
        return _Built(LossFactor(spec.table["parameter"], name=_name(spec), matrix=matrix))


class _PowerLawLaw(_Law):
    parameter_keys = ("coefficient", "exponent")
    parameter_kinds: ClassVar[dict[str, tuple[str, ...]]] = {"coefficient": ("factor",), "exponent": ("factor",)}

    @staticmethod
    def build(spec: LawSpec, structure: Structure, omega_max: float) -> _Built:
        t = spec.table
        return _Built(PowerLawStiffness(t["coefficient"], t["exponent"], omega_max=omega_max, name=_name(spec)))


def _point_list(spec: LawSpec, structure: Structure) -> Sequence[Any]:
    pts = _get(spec.table, "points", spec.path)
    if pts == "measurement":
        return structure.measurement_points
    if not isinstance(pts, Sequence) or isinstance(pts, str) or not pts:
        raise ModelError(f'{spec.path}.points: expected a list of points or "measurement", got {pts!r}')
    return pts


class _PointMassLaw(_Law):
    """A point mass (an accelerometer) at each listed point, moving with it in x, y, z: ``M += m sum R^T R``."""

    parameter_keys = ("parameter",)
    parameter_kinds: ClassVar[dict[str, tuple[str, ...]]] = {"parameter": ("mass",)}
    other_keys = ("points",)

    @staticmethod
    def build(spec: LawSpec, structure: Structure, omega_max: float) -> _Built:
        pts = _point_list(spec, structure)
        n = structure.input_vector.size
        part = np.zeros((n, n))
        seen = set()
        for i, ref in enumerate(pts):
            key = repr(ref)
            if key in seen:
                raise ModelError(f"{spec.path}.points[{i}]: {ref!r} is listed twice")
            seen.add(key)
            rows = structure.point_rows(ref, f"{spec.path}.points[{i}]")
            part += rows.T @ rows
        return _Built(None, (Contribution("M", spec.table["parameter"], part),))


def _attachment(spec: LawSpec, structure: Structure) -> NDArray[np.float64]:
    """``g``: the displacement along ``direction`` of ``point`` relative to ``to`` (ground by default)."""
    t = spec.table
    d = _direction(_get(t, "direction", spec.path), f"{spec.path}.direction")
    g = d @ structure.point_rows(_get(t, "point", spec.path), f"{spec.path}.point")
    other = t.get("to", "ground")
    if other != "ground":
        g = g - d @ structure.point_rows(other, f"{spec.path}.to")
        if not np.any(np.abs(g) > 1e-12):
            raise ModelError(f"{spec.path}.to: {other!r} moves with the point; the element would do nothing")
    return np.asarray(g)


class _GroundedSpringLaw(_Law):
    """A spring at a point along a direction, to the ground (or to another point): ``K += k g g^T``."""

    parameter_keys = ("parameter",)
    parameter_kinds: ClassVar[dict[str, tuple[str, ...]]] = {"parameter": ("stiffness",)}
    other_keys = ("point", "direction", "to")

    @staticmethod
    def build(spec: LawSpec, structure: Structure, omega_max: float) -> _Built:
        g = _attachment(spec, structure)
        return _Built(None, (Contribution("K", spec.table["parameter"], np.outer(g, g)),))


class _ResonatorLaw(_Law):
    parameter_keys = ("mass", "frequency", "damping")
    parameter_kinds: ClassVar[dict[str, tuple[str, ...]]] = {
        "mass": ("mass",),
        "frequency": ("frequency",),
        "damping": ("factor",),
    }
    other_keys = ("point", "direction", "to")

    @staticmethod
    def build(spec: LawSpec, structure: Structure, omega_max: float) -> _Built:
        g = _attachment(spec, structure)
        name = _name(spec)
        matrix = f"R_{name}"
        t = spec.table
        term = Resonator(t["mass"], t["frequency"], t["damping"], matrix=matrix, name=name)
        return _Built(term, (Contribution(matrix, None, np.outer(g, g)),))


def _mode_range(spec: LawSpec) -> tuple[int, int]:
    """``modes = [first, last]`` (1-based, inclusive) -> ``(start, stop)``; default all modes."""
    value = spec.table.get("modes")
    if value is None:
        return 0, _ALL_MODES
    path = f"{spec.path}.modes"
    if not isinstance(value, Sequence) or isinstance(value, str) or len(value) != 2:
        raise ModelError(f"{path}: expected [first, last] mode numbers (from 1, ascending frequency), got {value!r}")
    first, last = value
    for v in (first, last):
        if isinstance(v, bool) or not isinstance(v, int) or v < 1:
            raise ModelError(f"{path}: mode numbers are integers >= 1, got {v!r}")
    if last < first:
        raise ModelError(f"{path}: last mode {last} is below the first {first}")
    return first - 1, last


class _ModalDampingLaw(_Law):
    """A damping ratio for a range of undamped modes (:class:`ModalDamping`)."""

    parameter_keys = ("parameter",)
    parameter_kinds: ClassVar[dict[str, tuple[str, ...]]] = {"parameter": ("factor",)}
    other_keys = ("modes",)

    @staticmethod
    def build(spec: LawSpec, structure: Structure, omega_max: float) -> _Built:
        start, stop = _mode_range(spec)
        n = structure.input_vector.size
        if start >= n:
            raise ModelError(f"{spec.path}.modes: mode {start + 1} does not exist; the structure has {n} dofs")
        return _Built(None, modal=ModalDamping((spec.table["parameter"],), ((start, stop),), (_name(spec),)))


#: ``law = NAME`` of a ``[[terms]]`` table -> its registry entry.
LAWS: dict[str, type[_Law]] = {
    "inertia": _InertiaLaw,
    "elastic": _ElasticLaw,
    "viscous": _ViscousLaw,
    "frequency_stiffness": _FrequencyStiffnessLaw,
    "hysteretic": _HystereticLaw,
    "loss_factor": _LossFactorLaw,
    "power_law_stiffness": _PowerLawLaw,
    "point_mass": _PointMassLaw,
    "grounded_spring": _GroundedSpringLaw,
    "resonator": _ResonatorLaw,
    "modal_damping": _ModalDampingLaw,
}


def build_terms(
    specs: Sequence[LawSpec], structure: Structure, omega_max: float
) -> tuple[tuple[Term, ...], tuple[LinearMatrix, ...], ModalDamping | None]:
    """The terms of a file's ``[[terms]]`` and the structure's matrices with their contributions added.

    Parameters
    ----------
    specs : sequence of LawSpec
        Validated by :func:`~bayespelvis.model.spec.parse_model`.
    structure : Structure
        From the family.
    omega_max : float, rad/s

    Returns
    -------
    terms : tuple of Term
    matrices : tuple of LinearMatrix
        ``M, K, C`` (with point masses and supports added) and any new matrix.
    modal_damping : ModalDamping or None
        The ``modal_damping`` entries together.

    Raises
    ------
    ModelError
        If a point or direction is bad, or the file has no inertia term (naming the field).
    """
    matrices = {m.name: m for m in structure.matrices}
    terms: list[Term] = []
    modal: ModalDamping | None = None
    for spec in specs:
        built = LAWS[spec.law].build(spec, structure, omega_max)
        if built.term is not None:
            terms.append(built.term)
        if built.modal is not None:
            try:
                modal = built.modal if modal is None else modal.merged(built.modal)
            except ModelError as err:
                raise ModelError(f"{spec.path}.modes: {err}") from None
        for c in built.contributions:
            if c.parameter is None:
                n = c.part.shape[0]
                matrices[c.matrix] = LinearMatrix(c.matrix, (), np.zeros((0, n, n)), constant=c.part)
            else:
                matrices[c.matrix] = matrices[c.matrix].with_part(c.parameter, c.part)
    if not any(isinstance(t, Inertia) for t in terms):
        raise ModelError('terms: the model has no inertia term ([[terms]] law = "inertia")')
    return tuple(terms), tuple(matrices.values()), modal
