"""FRFs and analytic Jacobians on a fixed frequency grid, for the updating cost (Eq. 6).

The updating cost is evaluated thousands of times on one 12- or 56-line grid.
:class:`FRFKernel` is the interface the cost (:mod:`bayespelvis.update.cost`)
calls; the mathematics is the one modal/Woodbury engine of the FRFs and the
likelihood, :class:`bayespelvis.frf.derivatives.ModalJacobian` on the factors of
:meth:`bayespelvis.frf.modal_route.ModalEvaluator.factorize` (undamped modal basis
of ``(K, M)`` for any symmetric ``M``, one 8 x 8 inverse per line, forward
sensitivities in modal coordinates, the chain rule through the output laws, and
a direct solve where a line falls on an undamped natural frequency).
:class:`GeneralKernel` serves the models the modal route does not take (an
added matrix, such as a resonator's) through the direct solve.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
from numpy.typing import ArrayLike, NDArray

from bayespelvis.errors import ModelError, ParameterError
from bayespelvis.frf.derivatives import ModalJacobian
from bayespelvis.frf.modal_route import modal_applicable
from bayespelvis.model.assembly import PelvisModel

__all__ = ["FRFKernel", "GeneralKernel", "frf_kernel", "kernel_applicable"]


def kernel_applicable(model: PelvisModel) -> bool:
    """Whether :class:`FRFKernel` applies: the modal route (only ``M``, ``K`` and a factored ``C``).

    Any terms and output laws; other models take :class:`GeneralKernel`.

    Parameters
    ----------
    model : PelvisModel
    """
    return modal_applicable(model)


def frf_kernel(
    model: PelvisModel, omega: ArrayLike, parameters: Sequence[str] | None = None
) -> FRFKernel | GeneralKernel:
    """The fastest updating kernel for a model: :class:`FRFKernel` when it applies, else :class:`GeneralKernel`.

    Parameters
    ----------
    model : PelvisModel
    omega : (n_freq,) array_like, rad/s
    parameters : sequence of str, optional
        Names to differentiate by (default all).
    """
    if kernel_applicable(model):
        return FRFKernel(model, omega, parameters)
    return GeneralKernel(model, omega, parameters)


def _check_grid(
    model: PelvisModel, omega: ArrayLike, parameters: Sequence[str] | None
) -> tuple[NDArray[np.float64], tuple[str, ...]]:
    """Validated grid (n_freq,) rad/s and parameter names, ParameterError otherwise."""
    w = np.array(omega, dtype=float)
    if w.ndim != 1 or w.size == 0 or not np.all(np.isfinite(w)) or np.any(w < 0):
        raise ParameterError(f"omega must be a non-empty 1-d array of finite rad/s >= 0, got shape {w.shape}")
    names = tuple(model.parameters.names if parameters is None else parameters)
    model.parameters.indices(names)
    return w, names


class _Kernel:
    """What both kernels share: the grid, the names and the check of one parameter vector."""

    def __init__(self, model: PelvisModel, omega: ArrayLike, parameters: Sequence[str] | None = None) -> None:
        self.model = model
        self.omega, self.names = _check_grid(model, omega, parameters)

    def _check(self, theta: ArrayLike) -> NDArray[np.float64]:
        t = self.model.parameters.check(theta)
        if t.ndim != 1:
            raise ParameterError(f"the kernel takes one parameter vector, got shape {t.shape}")
        return t

    def _out(self, out: NDArray[np.complex128] | None) -> None:
        shape = (self.model.n_out, self.omega.size, len(self.names))
        if out is not None and (out.shape != shape or out.dtype != np.complex128):
            raise ParameterError(f"out must be a complex array of shape {shape}, got {out.shape}")


class FRFKernel(_Kernel):
    """FRFs and derivatives of a model on the modal route, on one grid, for many parameter vectors.

    Parameters
    ----------
    model : PelvisModel
        A model on the modal route (:func:`kernel_applicable`): any terms on ``M``,
        ``K``, ``C``, any output laws.
    omega : (n_freq,) array_like, rad/s
    parameters : sequence of str, optional
        Names to differentiate by, in Jacobian order (default: all of ``model.parameters``).

    Raises
    ------
    ModelError
        If the modal route does not apply (then use :class:`GeneralKernel`).
    ParameterError
        If ``omega`` is not a non-empty 1-d array of finite values >= 0, or a name is unknown.
    """

    def __init__(self, model: PelvisModel, omega: ArrayLike, parameters: Sequence[str] | None = None) -> None:
        if not kernel_applicable(model):
            raise ModelError(
                "FRFKernel needs a model on the modal route (only M, K and a factored C); use GeneralKernel"
            )
        super().__init__(model, omega, parameters)
        self._engine = ModalJacobian(model, self.omega, self.names)

    def frf(self, theta: ArrayLike) -> NDArray[np.complex128]:
        """The receptances of one full parameter vector.

        Parameters
        ----------
        theta : (n_param,) array_like
            Full parameter vector, SI units.

        Returns
        -------
        (n_out, n_freq) complex ndarray, m/N
        """
        return self._engine.frf(self._check(theta))

    def frf_jacobian(self, theta: ArrayLike) -> tuple[NDArray[np.complex128], NDArray[np.complex128]]:
        """FRFs and their derivatives with respect to :attr:`names` (layout of ``frf_jacobian``).

        Parameters
        ----------
        theta : (n_param,) array_like
            Full parameter vector, SI units.

        Returns
        -------
        H : (n_out, n_freq) complex ndarray, m/N
        dH : (n_p, n_out, n_freq) complex ndarray, m/N per SI unit of each parameter
        """
        return self._engine.frf_jacobian(self._check(theta))

    def frf_jacobian_ofp(
        self, theta: ArrayLike, out: NDArray[np.complex128] | None = None
    ) -> tuple[NDArray[np.complex128], NDArray[np.complex128]]:
        """As :meth:`frf_jacobian`, with ``dH`` in the layout (n_out, n_freq, n_p) (no transpose).

        Parameters
        ----------
        theta : (n_param,) array_like
            Full parameter vector, SI units.
        out : (n_out, n_freq, n_p) complex ndarray, optional
            Where to write ``dH`` (a caller that evaluates many Jacobians reuses one array;
            fresh arrays of this size cost more in page faults than in arithmetic).

        Returns
        -------
        H : (n_out, n_freq) complex ndarray, m/N
        dH : (n_out, n_freq, n_p) complex ndarray, m/N per SI unit (``out`` when given)
        """
        t = self._check(theta)
        self._out(out)
        return self._engine.frf_jacobian_ofp(t, out)


class GeneralKernel(_Kernel):
    """FRFs and derivatives of any model on one grid, with the interface of :class:`FRFKernel`.

    Through :func:`bayespelvis.frf.synthesis.frf` and
    :func:`bayespelvis.frf.derivatives.frf_jacobian` (the direct solve for the
    models the modal route does not take; output laws by the chain rule).

    Parameters
    ----------
    model : PelvisModel
    omega : (n_freq,) array_like, rad/s
    parameters : sequence of str, optional
        Names to differentiate by, in Jacobian order (default: all of ``model.parameters``).
    """

    def frf(self, theta: ArrayLike) -> NDArray[np.complex128]:
        """The receptances of one full parameter vector, (n_out, n_freq) complex, m/N."""
        from bayespelvis.frf.synthesis import frf

        return frf(self.model, self._check(theta), self.omega)

    def frf_jacobian(self, theta: ArrayLike) -> tuple[NDArray[np.complex128], NDArray[np.complex128]]:
        """FRFs (n_out, n_freq) and derivatives (n_p, n_out, n_freq) by :attr:`names`."""
        from bayespelvis.frf.derivatives import frf_jacobian

        return frf_jacobian(self.model, self._check(theta), self.omega, parameters=self.names)

    def frf_jacobian_ofp(
        self, theta: ArrayLike, out: NDArray[np.complex128] | None = None
    ) -> tuple[NDArray[np.complex128], NDArray[np.complex128]]:
        """As :meth:`FRFKernel.frf_jacobian_ofp`: ``dH`` in the layout (n_out, n_freq, n_p)."""
        self._out(out)
        h, dh = self.frf_jacobian(theta)
        dh_t = np.transpose(dh, (1, 2, 0))
        if out is None:
            return h, np.ascontiguousarray(dh_t)
        out[...] = dh_t
        return h, out
