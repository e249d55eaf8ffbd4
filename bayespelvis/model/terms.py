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

from abc import ABC, abstractmethod
from collections.abc import Mapping
from dataclasses import dataclass
from typing import ClassVar

import numpy as np
from numpy.typing import NDArray

__all__ = [
    "Elastic",
    "FrequencyStiffness",
    "Hysteretic",
    "Inertia",
    "Term",
    "Viscous",
    "paper_terms",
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
    omega_max : float, rad/s
        Maximal frequency of the range of interest.
    """

    omega_max: float = 2 * np.pi * 550.0
    name: str = "frequency_stiffness"
    matrix: str = "K"
    parameters: tuple[str, ...] = ("f_k",)
    affine: ClassVar[bool] = True

    def coefficient(self, omega: NDArray[np.float64], law: Mapping[str, FloatOrArray]) -> NDArray[np.complex128]:
        return np.asarray(law["f_k"] * omega / (4.0 * self.omega_max), dtype=complex)

    def coefficient_derivative(
        self, omega: NDArray[np.float64], law: Mapping[str, FloatOrArray], name: str
    ) -> NDArray[np.complex128]:
        if name != "f_k":
            raise KeyError(name)
        return np.asarray(omega / (4.0 * self.omega_max), dtype=complex)

    def polynomial(self, law: Mapping[str, float]) -> tuple[complex, complex, complex]:
        return (0j, -1j * float(law["f_k"]) / (4.0 * self.omega_max), 0j)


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
    omega_max : float, rad/s
        Maximal frequency of the range of interest.
    """

    omega_max: float = 2 * np.pi * 550.0
    name: str = "hysteretic"
    matrix: str = "C"
    parameters: tuple[str, ...] = ("f_c",)
    affine: ClassVar[bool] = True

    def coefficient(self, omega: NDArray[np.float64], law: Mapping[str, FloatOrArray]) -> NDArray[np.complex128]:
        return np.asarray(1j * (law["f_c"] * self.omega_max / 4.0) * np.ones_like(omega))

    def coefficient_derivative(
        self, omega: NDArray[np.float64], law: Mapping[str, FloatOrArray], name: str
    ) -> NDArray[np.complex128]:
        if name != "f_c":
            raise KeyError(name)
        return 1j * (self.omega_max / 4.0) * np.ones_like(omega, dtype=complex)

    def polynomial(self, law: Mapping[str, float]) -> tuple[complex, complex, complex]:
        return (1j * float(law["f_c"]) * self.omega_max / 4.0, 0j, 0j)


def paper_terms(omega_max: float) -> tuple[Term, ...]:
    """The five terms of Eq. 1 for a given ``omega_max`` (rad/s)."""
    return (
        Inertia(),
        Elastic(),
        FrequencyStiffness(omega_max=omega_max),
        Viscous(),
        Hysteretic(omega_max=omega_max),
    )
