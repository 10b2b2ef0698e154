"""Per-segment figures shared by the classifier, the result type and the exporters.

``vote``: the area-weighted majority class of each segment (or polygon);
``slope_azimuth``: slope and azimuth of unit normals; ``group_faces``: faces
grouped by integer keys; ``contiguous_labels``: labels renumbered 0..n-1;
``group_figures``: area, mean normal, slope, azimuth, confidence, centre and
heights of groups of faces (the one place they are computed:
``Segmentation.parts`` / ``segments`` and the GIS layer writer read them). One
module that ``classify``, ``result`` and the writers import, so none imports
another to reach them.
"""

from __future__ import annotations

import numpy as np


def slope_azimuth(normals: np.ndarray):
    """Slope (degrees from horizontal of the surface, 0 = flat, 90 = vertical) and
    azimuth (degrees clockwise from grid north of the horizontal normal component,
    NaN for horizontal surfaces) of (s, 3) unit normals. A zero normal (a face of
    zero area has none) gets NaN for both."""
    n = np.asarray(normals, dtype=np.float64)
    slope = np.degrees(np.arccos(np.clip(np.abs(n[:, 2]), 0, 1)))
    horiz = np.hypot(n[:, 0], n[:, 1])
    az = np.degrees(np.arctan2(n[:, 0], n[:, 1])) % 360.0
    az[horiz < 1e-9] = np.nan
    none = np.einsum("ij,ij->i", n, n) < 0.25
    slope[none] = np.nan
    az[none] = np.nan
    return slope, az


def vote(labels: np.ndarray, classes: np.ndarray, weights: np.ndarray):
    """Area-weighted majority class per segment, broadcast to its faces.

    Returns classes (m,) str and confidence (m,) = the winner's share of the segment area.
    """
    names, ci = np.unique(classes, return_inverse=True)
    seg, si = np.unique(labels, return_inverse=True)
    tally = np.zeros((len(seg), len(names)))
    np.add.at(tally, (si, ci), weights)
    total = tally.sum(axis=1)
    win = tally.argmax(axis=1)
    share = np.divide(tally[np.arange(len(seg)), win], total, out=np.ones(len(seg)), where=total > 0)
    return names[win][si], share[si]


def group_faces(*keys: np.ndarray):
    """Group faces by (m,) integer keys (primary first).

    Returns gid (m,) int64 group of each face (groups numbered in key order),
    order (m,) the faces sorted by group (by face index within a group) and
    starts (g,) the position in ``order`` where each group begins; ``order[starts]``
    is the first face of each group.
    """
    order = np.lexsort(keys[::-1])
    new = np.ones(len(order), dtype=bool)
    if len(order) > 1:
        new[1:] = np.any([k[order][1:] != k[order][:-1] for k in keys], axis=0)
    gid = np.empty(len(order), np.int64)
    gid[order] = np.cumsum(new) - 1
    return gid, order, np.flatnonzero(new)


def group_figures(gid, n, areas, normals, confidence, centroids, z_low, z_high) -> dict:
    """Figures of ``n`` groups of faces.

    Parameters
    ----------
    gid : (m,) int64, group of each face (0..n-1)
    areas : (m,) float64, face areas (m²); normals : (m, 3) float64, unit normals
    confidence : (m,) float64; centroids : (m, 3) float64, local coordinates
    z_low, z_high : (m,) float64, the lowest / highest vertex height of each face

    Returns a dict of (n,) arrays: ``area`` (sum of the face areas),
    ``normal_sum (n, 3)`` (area-weighted sum of the normals), ``mean_normal (n, 3)``
    (its unit vector, 0 where it is 0), ``slope`` and ``azimuth`` of the mean
    normal (``slope_azimuth``: degrees, grid north of the coordinates),
    ``confidence_sum`` (area-weighted sum), ``confidence`` (area-weighted mean;
    the plain mean of its faces for a group of zero area), ``center (n, 3)``
    (mean of the face centroids), ``z_min``, ``z_max`` and ``n_faces``.
    Sums run over the faces in face order (``np.bincount``).
    """
    count = np.bincount(gid, minlength=n)
    area = np.bincount(gid, areas, n)
    conf_sum = np.bincount(gid, confidence * areas, n)
    conf = np.divide(conf_sum, area, out=np.bincount(gid, confidence, n) / np.maximum(count, 1), where=area > 0)
    wn = np.stack([np.bincount(gid, normals[:, i] * areas, n) for i in range(3)], axis=1)
    ln = np.linalg.norm(wn, axis=1, keepdims=True)
    mean_n = np.divide(wn, ln, out=np.zeros_like(wn), where=ln > 0)
    slope, az = slope_azimuth(mean_n)
    center = np.stack([np.bincount(gid, centroids[:, i], n) for i in range(3)], axis=1)
    center /= np.maximum(count, 1)[:, None]
    z_min = np.full(n, np.inf)
    z_max = np.full(n, -np.inf)
    np.minimum.at(z_min, gid, z_low)
    np.maximum.at(z_max, gid, z_high)
    return {
        "area": area,
        "normal_sum": wn,
        "mean_normal": mean_n,
        "slope": slope,
        "azimuth": az,
        "confidence_sum": conf_sum,
        "confidence": conf,
        "center": center,
        "z_min": z_min,
        "z_max": z_max,
        "n_faces": count,
    }


def contiguous_labels(labels: np.ndarray) -> np.ndarray:
    """Relabel to 0..n-1 keeping the order of the values: (m,) int64.

    The mapping is monotone, so labels that are already contiguous are unchanged
    and per-segment arrays sorted by label stay aligned.
    """
    lab = np.asarray(labels)
    if lab.ndim != 1 or (lab.size and not np.issubdtype(lab.dtype, np.integer)):
        raise ValueError(f"labels must be a 1-d integer array, got shape {lab.shape} dtype {lab.dtype}")
    lab = lab.astype(np.int64, copy=False)
    if lab.size == 0:
        return lab.copy()
    if lab.min() >= 0 and lab.max() < 4 * lab.size + 1024:  # cheap path, no sort
        present = np.bincount(lab) > 0
        if present.all():
            return lab.copy()
        return (np.cumsum(present) - 1)[lab]
    return np.unique(lab, return_inverse=True)[1].astype(np.int64).reshape(-1)
