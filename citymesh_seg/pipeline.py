"""One building from mesh to Segmentation: segment with a registered method, then classify."""

from __future__ import annotations

import logging
import numbers

import numpy as np

from .classify import classify
from .mesh import BuildingMesh
from .result import Segmentation
from .segment import get_segmenter, resolve_method

log = logging.getLogger(__name__)


def make_segmenter(method: str | None = None, *, k=None, random_state=None, **params):
    """The segmenter a run uses, with every parameter checked before anything is read.
    ``method`` None: ``segment.DEFAULT_METHOD`` with its ``DEFAULT_PARAMS`` (kmeans++,
    preset=building); a named method runs with ``params`` as given (its paper preset).

    Raises ValueError naming the parameter: an unknown method or parameter, ``k``
    that is not an integer >= 1 (``2.5``, ``True``, ``'a'``, ``0``), ``k`` for a
    method without a number of segments (planar), or a value the method's own
    validation refuses (``n_segments=0``).
    """
    method, params = resolve_method(method, params)
    seg = get_segmenter(method, **params)
    names = seg.get_params()
    if k is not None:
        if "n_segments" not in names:
            raise ValueError(f"method {method!r} does not take a number of segments (k / --k)")
        if isinstance(k, bool) or not isinstance(k, numbers.Integral) or k < 1:
            raise ValueError(f"k must be an integer >= 1, got {k!r}")
        seg.set_params(n_segments=int(k))
    if random_state is not None and "random_state" in names:
        seg.set_params(random_state=random_state)
    seg._validate_once()
    return seg


def segment_mesh(
    mesh: BuildingMesh,
    method: str | None = None,
    *,
    k: int | None = None,
    per: str = "face",
    random_state=None,
    progress=None,
    **params,
) -> Segmentation:
    """Segment ``mesh`` with ``method`` and classify its faces.

    Parameters
    ----------
    method : a name from ``citymesh_seg.segment.available_methods()`` (its paper preset
        unless ``preset`` is given); None: kmeans++ with preset="building"
        (``segment.DEFAULT_METHOD`` / ``DEFAULT_PARAMS``)
    k : number of segments, for methods that take one (``n_segments``); None = the
        method's default (or its automatic choice); a default K larger than the
        building's faces becomes the number of faces
    per : "face" or "segment", see ``classify``
    random_state : seed, for methods that take one
    progress : ``progress(fraction, message) -> bool`` (False cancels)
    params : further parameters of the method

    Returns a Segmentation whose ``method`` and ``params`` record what was run.
    """
    method, params = resolve_method(method, params)
    seg = make_segmenter(method, k=k, random_state=random_state, **params)
    if k is not None and mesh.n_faces < int(k):
        raise ValueError(f"n_segments={k} exceeds the {mesh.n_faces} faces of building {mesh.id}")
    default_k = seg.get_params().get("n_segments")
    if (
        k is None
        and "n_segments" not in params
        and isinstance(default_k, (int, np.integer))
        and 0 < mesh.n_faces < default_k
    ):
        # the method's default K on a building smaller than K (a shed of 4 triangles):
        # one segment per face, not a failure; a K the user asked for is not changed
        log.info(
            "building %s has %d faces, fewer than the default K = %d: K = %d",
            mesh.id,
            mesh.n_faces,
            default_k,
            mesh.n_faces,
        )
        seg.set_params(n_segments=int(mesh.n_faces))
    labels = seg.fit(mesh, progress=progress).labels_
    return classify(mesh, labels, per=per, method=method, params=seg.get_params())


#: the options of segment_mesh / segment_points that are not the method's parameters
_RUN_OPTIONS = ("k", "per", "random_state", "progress")


def segment_item(item, method: str | None = None, **options):
    """:func:`segment_mesh` for a BuildingMesh, ``cloud.segment_points`` (a
    PointSegmentation) for a BuildingPoints; the same options."""
    from .points import BuildingPoints

    method, params = resolve_method(method, {key: v for key, v in options.items() if key not in _RUN_OPTIONS})
    options = {**{key: v for key, v in options.items() if key in _RUN_OPTIONS}, **params}
    if isinstance(item, BuildingPoints):
        from .cloud import segment_points

        return segment_points(item, method, **options)
    return segment_mesh(item, method, **options)
