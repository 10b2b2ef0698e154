"""Per-segment figures shared by the classifier, the result type and the exporters.

``vote``: the area-weighted majority class of each segment (or polygon);
``slope_azimuth``: slope and azimuth of unit normals. One module that
``classify``, ``result`` and the writers import, so none imports another to
reach them.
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
