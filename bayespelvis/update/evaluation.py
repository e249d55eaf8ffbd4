"""Updated parameters against the truth: parameter errors and modal errors (Section 4.3, Figs. 10-11).

The paper compares the identified physical parameters with the true ones and
computes the modal table of the updated model with the fixed-point solver
(Eqs. 9-15), so that the updating algorithm can be compared with the
modal-analysis tools in modal space. Errors are per mode number (modes sorted
by frequency, as in Figs. 10a-b); the MAC matrix between the true and the
updated shapes at the 28 outputs (Fig. 11) shows where modes switch (9/10 and
15/16 in the paper).
"""

from __future__ import annotations

import warnings
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from bayespelvis.errors import ConvergenceWarning, ParameterError
from bayespelvis.modal.fixed_point import ModalResult, fixed_point_modes
from bayespelvis.modal.tracking import mac_matrix
from bayespelvis.model.assembly import PelvisModel

__all__ = ["ModalComparison", "compare_to_truth", "parameter_errors"]


def parameter_errors(model: PelvisModel, theta: ArrayLike, truth: ArrayLike) -> NDArray[np.float64]:
    """Errors of a parameter vector: relative ``theta / truth - 1``, absolute where the truth is 0 (``f_k``, ``f_c``).

    Parameters
    ----------
    model : PelvisModel
    theta, truth : (n_param,) array_like
        SI units.

    Returns
    -------
    (n_param,) ndarray
        Fractions (0.01 = 1 %) or, for zero truths, absolute differences.
    """
    t = model.parameters.check(theta)
    u = model.parameters.check(truth)
    if t.ndim != 1 or u.ndim != 1:
        raise ParameterError("parameter_errors takes two single parameter vectors")
    zero = u == 0
    return np.asarray(np.where(zero, t - u, t / np.where(zero, 1.0, u) - 1.0), dtype=float)


@dataclass(frozen=True)
class ModalComparison:
    """Updated model against the true one, in parameter and modal space.

    Attributes
    ----------
    parameter_error : (n_param,) ndarray
        :func:`parameter_errors` (fractions; absolute for zero truths).
    frequency_error : (n_modes,) ndarray
        ``f_updated / f_true - 1`` per mode number (fractions).
    damping_error : (n_modes,) ndarray
        ``zeta_updated / zeta_true - 1`` per mode number (fractions).
    mac : (n_modes, n_modes) ndarray
        MAC between true (rows) and updated (columns) shapes at the outputs.
    true_modes, updated_modes : ModalResult
        Fixed-point tables (Eqs. 9-15).
    """

    parameter_error: NDArray[np.float64]
    frequency_error: NDArray[np.float64]
    damping_error: NDArray[np.float64]
    mac: NDArray[np.float64]
    true_modes: ModalResult
    updated_modes: ModalResult

    @property
    def mac_diagonal(self) -> NDArray[np.float64]:
        """MAC of each mode number with itself (1: the same shape)."""
        return np.asarray(np.diagonal(self.mac), dtype=float)

    @property
    def switched(self) -> tuple[int, ...]:
        """1-based modes whose best-matching updated shape is another mode number."""
        best = np.argmax(self.mac, axis=1)
        return tuple(int(r) + 1 for r in np.flatnonzero(best != np.arange(best.size)))


def compare_to_truth(model: PelvisModel, theta: ArrayLike, truth: ArrayLike) -> ModalComparison:
    """Compare updated parameters with the truth through the fixed-point solver.

    Parameters
    ----------
    model : PelvisModel
        The model that made the data (version A's constant model is the same
        model with ``f_k = f_c = 0`` in ``theta``).
    theta : (n_param,) array_like
        Updated full parameter vector, SI units.
    truth : (n_param,) array_like
        True full parameter vector, SI units.

    Returns
    -------
    ModalComparison
    """
    err = parameter_errors(model, theta, truth)
    with warnings.catch_warnings():
        warnings.simplefilter("error", ConvergenceWarning)
        true_modes = fixed_point_modes(model, truth)
        upd = fixed_point_modes(model, theta)
    return ModalComparison(
        parameter_error=err,
        frequency_error=upd.frequency_hz / true_modes.frequency_hz - 1.0,
        damping_error=upd.damping_ratio / true_modes.damping_ratio - 1.0,
        mac=mac_matrix(true_modes.shapes_out, upd.shapes_out),
        true_modes=true_modes,
        updated_modes=upd,
    )
