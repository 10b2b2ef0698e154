"""PointSegmentation: the result of segmenting and classifying one building's points."""

from __future__ import annotations

from dataclasses import dataclass, field, fields

import numpy as np

from ..points import BuildingPoints

#: ``surface_class`` codes of the LAS output's extra dimension (uint8)
CLASS_CODES = {"": 0, "RoofSurface": 1, "WallSurface": 2, "GroundSurface": 3, "OuterCeilingSurface": 4}


def _shared_strings(values) -> np.ndarray:
    """(n,) object array of str in which equal names are one str object: 8 bytes a
    point instead of 52 for numpy's <U13 (millions of points wait to be written)."""
    names, inv = np.unique(np.asarray(values, dtype=str), return_inverse=True)
    return np.array(names.tolist(), dtype=object)[inv.reshape(-1)]


@dataclass(frozen=True, eq=False)
class PointSegmentation:
    """Labels, classes and planes of one building's points, and its facets.

    points : BuildingPoints
    labels : (n,) int64, segment of each point (0..s-1; -1: in no segment)
    classes : (n,) object array of str, RoofSurface / WallSurface / GroundSurface /
        OuterCeilingSurface ('' none); equal names share one str object
    confidence : (n,) float64 in [0, 1]
    normals : (n, 3) float64, the oriented unit normals used to classify
    slope : (n,) float64 degrees of the point's segment plane from horizontal (NaN: none)
    azimuth : (n,) float64 degrees clockwise from grid north of that plane's
        downhill direction (NaN: none, or a flat plane)
    facets : Segmentation | None, the segments as polygons in their planes (a mesh
        of facet polygons with one segment per facet): what GIS layers at the
        segment level, CityGML and CityJSON write
    method : str | None, params : dict
    """

    points: BuildingPoints
    labels: np.ndarray
    classes: np.ndarray
    confidence: np.ndarray
    normals: np.ndarray
    slope: np.ndarray
    azimuth: np.ndarray
    facets: object = None
    method: str | None = None
    params: dict = field(default_factory=dict)

    _ARRAYS = ("labels", "classes", "confidence", "normals", "slope", "azimuth")

    def __post_init__(self):
        n = self.points.n_points
        for name in self._ARRAYS:
            a = _shared_strings(getattr(self, name)) if name == "classes" else np.array(getattr(self, name), copy=True)
            if len(a) != n:
                raise ValueError(f"{name} of {self.points.id} has {len(a)} entries for {n} points")
            a.setflags(write=False)
            object.__setattr__(self, name, a)

    def __getstate__(self) -> dict:
        return {f.name: getattr(self, f.name) for f in fields(self)}

    def __setstate__(self, state: dict) -> None:
        for name in self._ARRAYS:
            state[name].setflags(write=False)
        for name, value in state.items():
            object.__setattr__(self, name, value)

    # the cloud's id, CRSs and attributes: what a run's CRS and input checks read of
    # any result (``getattr(item, "mesh", item)``)
    @property
    def id(self) -> str:
        return self.points.id

    @property
    def crs(self):
        return self.points.crs

    @property
    def source_crs(self):
        return self.points.source_crs

    @property
    def attributes(self):
        return self.points.attributes

    @property
    def class_codes(self) -> np.ndarray:
        """(n,) uint8 ``CLASS_CODES`` of ``classes`` (0 for a class without a code)."""
        names, inv = np.unique(self.classes, return_inverse=True)
        codes = np.array([CLASS_CODES.get(str(c), 0) for c in names], np.uint8)
        return codes[inv.reshape(-1)] if len(names) else np.zeros(0, np.uint8)

    def class_areas(self) -> dict:
        """Area per class of the facets (m2), as ``Segmentation.class_areas``."""
        return self.facets.class_areas() if self.facets is not None else {}
