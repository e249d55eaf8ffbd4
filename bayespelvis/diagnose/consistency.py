"""A model-free consistency test: combinations of the outputs that no ``M, C, K`` can excite.

Receptances of the model are ``H = T Z^-1 b``: every line's output vector lies
in the column space of the output map ``T`` (n_out x n_dof), whatever the
parameters. When there are more outputs than dofs (the pelvis: 28 outputs of 18
rigid-body dofs, each bone's 9 point outputs spanning its 6 dofs), the left null
space ``N`` (n_out x n_null, orthonormal, ``N^T T = 0``) gives ``n_null``
combinations ``y = N^T D`` of the recording that are pure noise if the
measurement chain is what the model says. Structural physics the model leaves
out (a sensor mass, a support, other damping) moves the dofs and stays in the
span of ``T``: invisible here. Measurement-chain errors do not: a wrong gain or
sensor direction on one channel, or a delay on one channel, breaks the
rigid-body relation. A delay common to all channels multiplies the whole output
vector by one complex number and stays consistent.

Under Eq. 8 noise each combination ``N_i^T e`` is a sum of ``n_out`` independent
terms of variance ``g^2`` (complex), so ``E |y|^2 = g^2`` exactly: the mean of
``|y|^2`` estimates ``g`` from the recording without any fit -- estimating ``g``
from the misfit would hide the misfit. With ``g`` known (the file's ``g=``),
``sum |y|^2 / g^2`` tests the recording, its null distribution from a
parametric bootstrap of Eq. 8 noise. Per channel, the share of ``y`` that a
change of that one channel explains (``y ~ a N[c, :]``, one complex ``a`` per
line) locates the channel.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from bayespelvis.frf.noise import eq8_noise

__all__ = ["Consistency", "consistency_test", "null_space"]


@dataclass(frozen=True)
class Consistency:
    """Result of :func:`consistency_test`.

    Attributes
    ----------
    n_null : int
        Number of noise-only combinations per line (0: the test is not available).
    statistic : float
        ``sum |N^T D|^2 / g^2`` over combinations and lines (nan without ``g``).
    dof : int
        ``n_null x n_lines`` complex combinations.
    p_value : float
        Bootstrap p-value (nan when ``g`` was estimated here or ``n_null = 0``).
    g_estimate : float, m/N
        ``sqrt(mean |N^T D|^2)`` (nan when ``n_null = 0``).
    channel_share : (n_out,) ndarray
        Fraction of ``sum |y|^2`` that a free complex change of each single channel explains.
    worst_channel : int
        Channel with the largest share (-1 when not available).
    g2_relative_sd : float
        Relative standard error of ``g_estimate**2`` under Eq. 8 noise (``sd(g_hat^2) / g^2``: the per-line sums
        of ``|y|^2`` are independent across lines; their variance from one simulated draw of unit noise), nan
        when not available. A test that uses ``g_estimate`` carries it in its null
        (:func:`bayespelvis.diagnose.detect.null_draws`).
    """

    n_null: int
    statistic: float
    dof: int
    p_value: float
    g_estimate: float
    channel_share: NDArray[np.float64]
    worst_channel: int
    g2_relative_sd: float = float("nan")

    @property
    def available(self) -> bool:
        """Whether the outputs outnumber the dofs they observe."""
        return self.n_null > 0


def null_space(output_map: NDArray[np.float64], rtol: float = 1e-10) -> NDArray[np.float64]:
    """Orthonormal basis (n_out, n_null) of the left null space of ``T`` (``N^T T = 0``)."""
    u, s, _ = np.linalg.svd(output_map, full_matrices=True)
    rank = int(np.sum(s > rtol * s[0])) if s.size else 0
    return np.asarray(u[:, rank:])


def _channel_share(y: NDArray[np.complex128], n: NDArray[np.float64]) -> NDArray[np.float64]:
    """Per channel c: share of ``||y||^2`` explained by ``y_f ~ a_f N[c, :]`` (one complex ``a_f`` per line)."""
    total = float(np.sum(np.abs(y) ** 2))
    if total == 0:
        return np.zeros(n.shape[0])
    norms = np.sum(n**2, axis=1)  # (n_out,)
    proj = n @ y  # (n_out, F): N[c, :] . y_f
    with np.errstate(invalid="ignore", divide="ignore"):
        explained = np.sum(np.abs(proj) ** 2, axis=1) / norms
    return np.asarray(np.where(norms > 1e-12, explained / total, 0.0))


def consistency_test(
    output_map: NDArray[np.float64],
    h: NDArray[np.complex128],
    g: float | None,
    rng: np.random.Generator,
    n_boot: int = 1000,
) -> Consistency:
    """Test that the recording lies in the span of the output map (module docstring).

    Parameters
    ----------
    output_map : (n_out, n_dof) ndarray
        ``T`` of the model, rows in the order of the data's outputs.
    h : (n_out, n_freq) complex ndarray, m/N
        Recorded receptances.
    g : float or None, m/N
        Eq. 8 noise amplitude; None: estimated here (then no p-value).
    rng : numpy.random.Generator
        For the bootstrap.
    n_boot : int
        Bootstrap draws of the null.
    """
    n = null_space(output_map)
    n_null, n_freq = n.shape[1], h.shape[1]
    if n_null == 0:
        return Consistency(0, float("nan"), 0, float("nan"), float("nan"), np.zeros(h.shape[0]), -1)
    y = n.T @ h  # (n_null, F)
    g_est = float(np.sqrt(np.mean(np.abs(y) ** 2)))
    share = _channel_share(y, n)
    per_line = np.sum(np.abs(n.T @ eq8_noise(h.shape, 1.0, rng)) ** 2, axis=0)  # (F,), unit noise
    rel_sd = float(np.std(per_line, ddof=1) / np.mean(per_line) / np.sqrt(n_freq)) if n_freq > 1 else float("nan")
    if g is None:
        return Consistency(
            n_null, float("nan"), n_null * n_freq, float("nan"), g_est, share, int(np.argmax(share)), rel_sd
        )
    stat = float(np.sum(np.abs(y) ** 2) / g**2)
    null = np.empty(n_boot)
    for b in range(n_boot):
        e = eq8_noise(h.shape, 1.0, rng)
        null[b] = np.sum(np.abs(n.T @ e) ** 2)
    p = float((1 + np.sum(null >= stat)) / (n_boot + 1))
    return Consistency(n_null, stat, n_null * n_freq, p, g_est, share, int(np.argmax(share)), rel_sd)
