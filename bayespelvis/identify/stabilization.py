"""Stabilization diagram and automatic selection of physical poles.

**Status.** Each pole of order ``n`` is compared with the nearest pole (in the
s-plane) of the previous order computed: ``f`` if its frequency changed by less
than ``tol_frequency`` (relative), ``d`` if the damping ratio also changed by
less than ``tol_damping`` (relative), ``v`` if frequency and the shape's MAC
``>= tol_mac`` hold, ``s`` if all three hold; ``o`` otherwise, ``u`` for a pole
with ``Re lambda >= 0`` (never selected).

**Selection** (how the physical poles are chosen). The fully stable poles
(``s``) of all orders are clustered by complete-linkage hierarchical clustering
with the distance ``max(|lambda_i - lambda_j| / (cluster_width sigma),
(1 - MAC_ij) / (1 - cluster_mac))`` where ``sigma = |lambda| max(zeta,
zeta_floor)`` is the half bandwidth of the mode (so two poles join when they lie
within ``cluster_width`` half-bandwidths and have similar shapes; complete
linkage means every pair of a cluster does). A cluster that holds stable poles
at ``min_stable`` or more orders is a physical mode; its representative is its
pole at the highest order (the least biased one; at that order the member
closest to the cluster's median pole when there are several). Reported in the
result's warnings: a cluster with two poles at one order (a duplicated pole), two
selected modes within one half bandwidth of each other (maybe one mode split in
two, maybe two modes that cannot be separated), and clusters stable over fewer
than ``min_stable`` but at least ``min_stable // 2`` orders (not selected:
unstable across orders).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray
from scipy.cluster.hierarchy import fcluster, linkage
from scipy.spatial.distance import squareform

from bayespelvis.errors import ParameterError
from bayespelvis.identify.results import ModeWarning, StabilizationDiagram, damping_of, frequency_of
from bayespelvis.modal.tracking import mac_matrix

#: Poles within this fraction of the band's upper edge are dropped (edge roots, not modes).
EDGE_MARGIN = 2e-3

__all__ = ["EDGE_MARGIN", "SelectionCriteria", "StabilityCriteria", "build_diagram", "select_poles"]


@dataclass(frozen=True)
class StabilityCriteria:
    """Tolerances of the stabilization status (defaults: 1 % frequency, 5 % damping, MAC 0.98)."""

    tol_frequency: float = 0.01
    tol_damping: float = 0.05
    tol_mac: float = 0.98

    def __post_init__(self) -> None:
        for name in ("tol_frequency", "tol_damping"):
            v = getattr(self, name)
            if not 0 < v < 1:
                raise ParameterError(f"{name} {v}: must lie in (0, 1)")
        if not 0 < self.tol_mac <= 1:
            raise ParameterError(f"tol_mac {self.tol_mac}: must lie in (0, 1]")


@dataclass(frozen=True)
class SelectionCriteria:
    """Clustering of stable poles into physical modes (see the module docstring)."""

    cluster_width: float = 0.2
    cluster_mac: float = 0.9
    zeta_floor: float = 2e-3
    min_stable: int | None = None

    def __post_init__(self) -> None:
        if not self.cluster_width > 0:
            raise ParameterError(f"cluster_width {self.cluster_width}: must be positive")
        if not 0 <= self.cluster_mac < 1:
            raise ParameterError(f"cluster_mac {self.cluster_mac}: must lie in [0, 1)")
        if not self.zeta_floor > 0:
            raise ParameterError(f"zeta_floor {self.zeta_floor}: must be positive")
        if self.min_stable is not None and self.min_stable < 1:
            raise ParameterError(f"min_stable {self.min_stable}: must be >= 1")

    def min_count(self, n_orders: int) -> int:
        """Orders a cluster must be stable at (default ``max(3, n_orders // 8)``)."""
        return int(self.min_stable) if self.min_stable is not None else max(3, n_orders // 8)


def _unit(shapes: NDArray[np.complex128]) -> NDArray[np.complex128]:
    norm = np.linalg.norm(shapes, axis=0)
    norm[norm == 0] = 1.0
    return shapes / norm


def build_diagram(
    fits: list[tuple[int, NDArray[np.complex128], NDArray[np.complex128]]],
    band_hz: NDArray[np.float64],
    criteria: StabilityCriteria,
) -> StabilizationDiagram:
    """Stabilization status of the poles of successive orders.

    Parameters
    ----------
    fits : list of (order, poles (n,), shapes (n_out, n))
        Poles of each order, in the order computed (only upper-half-plane poles
        inside the band are kept).
    band_hz : (2,) ndarray, Hz
    criteria : StabilityCriteria
    """
    lo, hi = 2 * np.pi * band_hz[0], 2 * np.pi * band_hz[1]
    orders, poles, shapes, status = [], [], [], []
    prev_p: NDArray[np.complex128] | None = None
    prev_v: NDArray[np.complex128] | None = None
    for n, p, v in fits:
        # a pole at the top edge is the z = -1 (Nyquist) root that absorbs the growth of s^p terms
        keep = (p.imag > 0) & (p.imag >= lo) & (p.imag < hi * (1 - EDGE_MARGIN)) & np.isfinite(p)
        p, v = p[keep], _unit(v[:, keep])
        st = np.full(p.size, "o", dtype="<U1")
        if prev_p is not None and prev_p.size and p.size and prev_v is not None:
            j = np.argmin(np.abs(p[:, None] - prev_p[None, :]), axis=1)
            q = prev_p[j]
            df = np.abs(p.imag - q.imag) / p.imag <= criteria.tol_frequency
            zp, zq = damping_of(p), damping_of(q)
            with np.errstate(divide="ignore", invalid="ignore"):
                dd = np.abs(zp - zq) / np.abs(zp) <= criteria.tol_damping
            macs = np.abs(np.sum(v.conj() * prev_v[:, j], axis=0)) ** 2
            dv = macs >= criteria.tol_mac
            st[df] = "f"
            st[df & dd] = "d"
            st[df & dv & ~dd] = "v"
            st[df & dd & dv] = "s"
        st[p.real >= 0] = "u"
        orders.append(np.full(p.size, n))
        poles.append(p)
        shapes.append(v)
        status.append(st)
        prev_p, prev_v = p, v
    n_out = fits[0][2].shape[0] if fits else 0
    all_p = np.concatenate(poles) if poles else np.zeros(0, complex)
    return StabilizationDiagram(
        order=np.concatenate(orders).astype(int) if orders else np.zeros(0, int),
        poles=all_p,
        shapes=np.concatenate(shapes, axis=1) if shapes else np.zeros((n_out, 0), complex),
        status=np.concatenate(status) if status else np.zeros(0, "<U1"),
        cluster=np.full(all_p.size, -1),
        selected=np.zeros(all_p.size, dtype=bool),
        orders=np.array([f[0] for f in fits], dtype=int),
        band_hz=np.asarray(band_hz, dtype=float),
        criteria={
            "tol_frequency": criteria.tol_frequency,
            "tol_damping": criteria.tol_damping,
            "tol_mac": criteria.tol_mac,
        },
    )


def _distance(p: NDArray[np.complex128], v: NDArray[np.complex128], sel: SelectionCriteria) -> NDArray[np.float64]:
    half = np.abs(p) * np.maximum(damping_of(p), sel.zeta_floor)
    width = np.maximum(half[:, None], half[None, :]) * sel.cluster_width
    d_pole = np.abs(p[:, None] - p[None, :]) / width
    d_mac = (1.0 - mac_matrix(v, v)) / (1.0 - sel.cluster_mac)
    d = np.maximum(d_pole, d_mac)
    np.fill_diagonal(d, 0.0)
    return np.asarray(0.5 * (d + d.T))


def select_poles(
    diagram: StabilizationDiagram, selection: SelectionCriteria, method: str
) -> tuple[StabilizationDiagram, NDArray[np.intp], list[ModeWarning]]:
    """Cluster the stable poles and pick one pole per physical mode.

    Returns
    -------
    diagram : StabilizationDiagram
        With ``cluster`` and ``selected`` filled in.
    index : (n_modes,) ndarray of int
        Indices (into the diagram's poles) of the selected poles, by frequency.
    warnings : list of ModeWarning
        Each with the frequency it is about (so that a caller analysing
        sub-bands can keep those in the part it answers for).
    """
    from dataclasses import replace

    band = f"band {diagram.band_hz[0]:g}-{diagram.band_hz[1]:g} Hz"
    span = f"orders {diagram.orders.min()}-{diagram.orders.max()}" if diagram.orders.size else "no orders"
    stable = np.flatnonzero(diagram.status == "s")
    cluster = np.full(diagram.poles.size, -1)
    selected = np.zeros(diagram.poles.size, dtype=bool)
    warnings: list[ModeWarning] = []
    need = selection.min_count(diagram.orders.size)
    band_hz = (float(diagram.band_hz[0]), float(diagram.band_hz[1]))
    if stable.size == 0:
        warnings.append(ModeWarning(f"{method}: no stable pole in {band}, {span}", "unstable", band_hz=band_hz))
        return replace(diagram, cluster=cluster, selected=selected), np.zeros(0, dtype=np.intp), warnings
    if stable.size == 1:
        labels = np.array([1])
    else:
        d = _distance(diagram.poles[stable], diagram.shapes[:, stable], selection)
        labels = fcluster(linkage(squareform(d, checks=False), method="complete"), t=1.0, criterion="distance")
    chosen = _representatives(diagram, stable, labels, cluster, need, method, warnings)
    idx = np.array(sorted(chosen, key=lambda i: diagram.poles[i].imag), dtype=np.intp)
    idx = _merge_duplicates(diagram, idx, cluster, selection, method, band, warnings)
    selected[idx] = True
    warnings += _close_modes(diagram, idx, selection, f"{method}: ", f"{band}, {span}")
    return replace(diagram, cluster=cluster, selected=selected), idx, warnings


def _representatives(
    diagram: StabilizationDiagram,
    stable: NDArray[np.intp],
    labels: NDArray[np.int_],
    cluster: NDArray[np.int_],
    need: int,
    method: str,
    warnings: list[ModeWarning],
) -> list[int]:
    """One pole per cluster stable at ``need`` orders or more (``cluster`` and ``warnings`` filled in)."""
    band = f"band {diagram.band_hz[0]:g}-{diagram.band_hz[1]:g} Hz"
    span = f"orders {diagram.orders.min()}-{diagram.orders.max()}"
    band_hz = (float(diagram.band_hz[0]), float(diagram.band_hz[1]))
    chosen: list[int] = []
    for c in np.unique(labels):
        members = stable[labels == c]
        n_orders = np.unique(diagram.order[members]).size
        f_med = float(np.median(frequency_of(diagram.poles[members])))
        if n_orders < need:
            if n_orders >= max(2, need // 2):
                msg = (
                    f"{method}: pole near {f_med:.4g} Hz stable at only {n_orders} orders (< {need}) in {band}, "
                    f"{span}: unstable across orders, not selected"
                )
                warnings.append(ModeWarning(msg, "unstable", frequencies_hz=(f_med,), band_hz=band_hz))
            continue
        cluster[members] = len(chosen)
        at_top = members[diagram.order[members] == diagram.order[members].max()]
        counts = np.bincount(diagram.order[members])
        if counts.max() > 1:
            msg = (
                f"{method}: {counts.max()} poles near {f_med:.4g} Hz at order {int(np.argmax(counts))} in {band}: "
                "duplicated pole, one kept"
            )
            warnings.append(ModeWarning(msg, "duplicated", frequencies_hz=(f_med,), band_hz=band_hz))
        med = np.median(diagram.poles[members].real) + 1j * np.median(diagram.poles[members].imag)
        chosen.append(int(at_top[np.argmin(np.abs(diagram.poles[at_top] - med))]))
    return chosen


def _close_modes(
    diagram: StabilizationDiagram, idx: NDArray[np.intp], selection: SelectionCriteria, prefix: str, where: str
) -> list[ModeWarning]:
    """Warnings for neighbouring selected modes within one half bandwidth of each other."""
    p = diagram.poles[idx]
    half = np.abs(p) * np.maximum(damping_of(p), selection.zeta_floor)
    out = []
    for a in range(idx.size - 1):
        if abs(p[a + 1] - p[a]) < max(half[a], half[a + 1]):
            fa, fb = frequency_of(p[a : a + 2])
            msg = (
                f"{prefix}modes at {fa:.5g} and {fb:.5g} Hz lie within one half bandwidth in {where}: "
                "one mode split in two, or two modes that may not be separated"
            )
            band_hz = (float(diagram.band_hz[0]), float(diagram.band_hz[1]))
            out.append(ModeWarning(msg, "close", frequencies_hz=(float(fa), float(fb)), band_hz=band_hz))
    return out


def _merge_duplicates(
    diagram: StabilizationDiagram,
    idx: NDArray[np.intp],
    cluster: NDArray[np.int_],
    selection: SelectionCriteria,
    method: str,
    band: str,
    warnings: list[ModeWarning],
) -> NDArray[np.intp]:
    """Keep one of two selected poles closer than ``cluster_width`` half bandwidths (the larger cluster's).

    Such a pair passed the clustering only because its shape estimates differ (MAC below
    ``cluster_mac``), which for one physical mode happens when its shape is noisy.
    """
    keep = list(idx)
    changed = True
    while changed and len(keep) > 1:
        changed = False
        p = diagram.poles[keep]
        half = np.abs(p) * np.maximum(damping_of(p), selection.zeta_floor) * selection.cluster_width
        for a in range(len(keep) - 1):
            if abs(p[a + 1] - p[a]) < max(half[a], half[a + 1]):
                size = [int(np.sum(cluster == cluster[keep[a + i]])) for i in (0, 1)]
                drop = a if size[0] < size[1] else a + 1
                f_pair = frequency_of(p[a : a + 2])
                warnings.append(
                    ModeWarning(
                        f"{method}: two selected poles at {f_pair[0]:.5g} and {f_pair[1]:.5g} Hz in {band} are closer "
                        f"than {selection.cluster_width} half bandwidths: duplicated pole, one kept",
                        "duplicated",
                        frequencies_hz=(float(f_pair[0]), float(f_pair[1])),
                        band_hz=(float(diagram.band_hz[0]), float(diagram.band_hz[1])),
                    )
                )
                keep.pop(drop)
                changed = True
                break
    return np.array(keep, dtype=np.intp)
