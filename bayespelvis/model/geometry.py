"""Rigid-body kinematics of the 3-body pelvis: bodies, dofs and projection vectors.

Conventions (``shared/models/README.md``): bodies ``[ilium_L, ilium_R, sacrum]``,
6 dofs each ``[ux, uy, uz, rx, ry, rz]`` (translation of the centre of gravity,
small rotations about axes through it). The displacement of a point ``p`` of
body ``B`` along a unit vector ``n`` is ``g . q`` with ``g = [n ; (p - cg_B) x n]``
in body B's 6 slots.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray

from bayespelvis.errors import ModelError

__all__ = ["BODIES", "DOF_LABELS", "N_DOF", "mirror", "projection"]

#: Bodies in dof order.
BODIES: tuple[str, ...] = ("ilium_L", "ilium_R", "sacrum")
#: Number of dofs of the model (3 rigid bodies x 6).
N_DOF = 18
#: Label of each dof, e.g. ``"ilium_L.ux"``.
DOF_LABELS: tuple[str, ...] = tuple(f"{b}.{d}" for b in BODIES for d in ("ux", "uy", "uz", "rx", "ry", "rz"))


def mirror(p: ArrayLike) -> NDArray[np.float64]:
    """Mirror image ``(-x, y, z)`` of a point or direction (left -> right side)."""
    q = np.array(p, dtype=float)
    q[..., 0] *= -1.0
    return q


def projection(body: str, point: ArrayLike, direction: ArrayLike, cg: ArrayLike) -> NDArray[np.float64]:
    """Row vector ``g`` (18,) with ``g . q`` = displacement of ``point`` of ``body`` along ``direction``.

    Parameters
    ----------
    body : str
        One of :data:`BODIES`.
    point : (3,) array_like, m
        Point on the body.
    direction : (3,) array_like
        Direction, normalised here.
    cg : (3,) array_like, m
        Centre of gravity of the body.
    """
    if body not in BODIES:
        raise ModelError(f"body {body!r} must be one of {BODIES}")
    n = np.asarray(direction, dtype=float)
    n = n / np.linalg.norm(n)
    r = np.asarray(point, dtype=float) - np.asarray(cg, dtype=float)
    g = np.zeros(N_DOF)
    s = 6 * BODIES.index(body)
    g[s : s + 3] = n
    g[s + 3 : s + 6] = np.cross(r, n)
    return g
