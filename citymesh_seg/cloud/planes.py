"""Least-squares planes of labelled point sets, vectorized over the labels.

A plane is ``n . x = d`` with ``n`` the unit normal (the eigenvector of the
smallest eigenvalue of the points' covariance) and ``d`` its offset, in the
points' (local) coordinates; ``rms`` is the root mean square distance of the
label's points from it.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np


class Planes(NamedTuple):
    """normal (s, 3) unit, offset (s,), centroid (s, 3), rms (s,) in coordinate
    units, count (s,) points per label; labels without points: NaN."""

    normal: np.ndarray
    offset: np.ndarray
    centroid: np.ndarray
    rms: np.ndarray
    count: np.ndarray


def fit_planes(points: np.ndarray, labels: np.ndarray, n_labels: int) -> Planes:
    """The least-squares plane of the points of each label 0..n_labels-1 (labels < 0
    are ignored). points (n, 3), labels (n,) int."""
    ok = labels >= 0
    p, lab = points[ok], labels[ok]
    cnt = np.bincount(lab, minlength=n_labels).astype(np.float64)
    safe = np.where(cnt > 0, cnt, 1.0)
    c = np.stack([np.bincount(lab, p[:, i], n_labels) for i in range(3)], axis=1) / safe[:, None]
    q = p - c[lab]
    outer = q[:, :, None] * q[:, None, :]  # (n, 3, 3)
    cov = np.stack([np.bincount(lab, outer[:, i, j], n_labels) for i in range(3) for j in range(3)], axis=1)
    cov = cov.reshape(n_labels, 3, 3) / safe[:, None, None]
    w, v = np.linalg.eigh(cov)  # ascending eigenvalues
    normal = v[:, :, 0]
    normal = np.where(normal[:, 2:3] < 0, -normal, normal)  # up; a vertical plane keeps eigh's sign
    offset = np.einsum("ij,ij->i", normal, c)
    rms = np.sqrt(np.maximum(w[:, 0], 0.0))
    empty = cnt == 0
    normal[empty], offset[empty], c[empty], rms[empty] = np.nan, np.nan, np.nan, np.nan
    return Planes(normal, offset, c, rms, cnt.astype(np.int64))


def plane_distance(points: np.ndarray, normal: np.ndarray, offset: np.ndarray) -> np.ndarray:
    """|n . x - d| of each point (..., 3) from the plane (..., 3), (...,) broadcast."""
    return np.abs(np.einsum("...i,...i->...", points, normal) - offset)
