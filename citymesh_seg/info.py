"""Summaries of input files: what ``citymesh-seg info`` prints.

One pass over the file's buildings (streaming: one building in memory at a time).
"""

from __future__ import annotations

import numpy as np

from . import georef
from .io import open_stream


def file_info(path, **options) -> dict:
    """Summary of one file.

    Returns a dict with keys ``path, format, version, crs, metric_crs, buildings,
    polygons, triangles, points (of point clouds' buildings), bbox, truth_classes, skipped`` (and ``skipped_polygons``,
    the first 20 (id, reason) pairs). ``crs`` is ``{"epsg", "name"}`` of the file's
    CRS or None; ``bbox`` is ``[xmin, ymin, zmin, xmax, ymax, zmax]`` in the file's
    CRS (x = easting or longitude), or None for a file without buildings.
    """
    stream = open_stream(path, **options)
    n_b = n_p = n_t = n_skip = 0
    skipped_geoms: list = []
    classes: dict[str, int] = {}
    skipped: list = []
    lo = np.full(3, np.inf)
    hi = np.full(3, -np.inf)
    metric = None
    n_pts = 0
    for mesh in stream:
        n_b += 1
        if not hasattr(mesh, "polygons"):  # a point cloud's building
            n_pts += mesh.n_points
            pts = mesh.real_points
            lo, hi = np.minimum(lo, pts.min(axis=0)), np.maximum(hi, pts.max(axis=0))
            continue
        n_p += len(mesh.polygons)
        n_t += mesh.n_faces
        n_skip += len(mesh.skipped)
        skipped.extend(mesh.skipped[: max(0, 20 - len(skipped))])
        skipped_geoms.extend((mesh.id, *g) for g in mesh.attributes.get("skipped_geometries", ()))
        for k, v in mesh.truth_polygon_counts().items():
            classes[k] = classes.get(k, 0) + v
        if mesh.n_vertices:
            pts = mesh.real_vertices
            if mesh.crs is not None and mesh.source_crs is not None and mesh.source_crs != mesh.crs:
                metric = mesh.crs
                pts = georef.transform(pts, mesh.crs, mesh.source_crs)
            lo = np.minimum(lo, pts.min(axis=0))
            hi = np.maximum(hi, pts.max(axis=0))
    meta = stream.meta
    return {
        "path": str(path),
        "format": meta.get("format"),
        "version": meta.get("version"),
        "crs": georef.epsg_label(meta.get("crs")),
        "metric_crs": georef.epsg_label(metric),
        "buildings": n_b,
        "polygons": n_p,
        "triangles": n_t,
        "points": n_pts,
        "bbox": np.r_[lo, hi].tolist() if n_b and np.isfinite(lo).all() else None,
        "truth_classes": dict(sorted(classes.items())),
        "skipped": n_skip,
        "skipped_polygons": [list(s) for s in skipped],
        "failed": [
            [str(w), str(m)] for key in ("failed_buildings", "failed_features") for w, m in (meta.get(key) or ())
        ],
        "skipped_geometries": len(skipped_geoms),
        "skipped_geometry_list": [list(map(str, g)) for g in skipped_geoms[:20]],
    }


def format_info(info: dict) -> str:
    """Human-readable block for one file's summary."""
    crs = info["crs"]
    crs_s = (
        f"EPSG:{crs['epsg']} ({crs['name']})"
        if crs and crs["epsg"]
        else (crs["name"] if crs else "none (not georeferenced)")
    )
    lines = [
        f"{info['path']}",
        f"  format     {info['format']} {info['version'] or ''}".rstrip(),
        f"  crs        {crs_s}",
    ]
    if info.get("metric_crs"):
        m = info["metric_crs"]
        lines.append(f"  metric crs EPSG:{m['epsg']} ({m['name']}) used for geometry")
    lines.append(f"  buildings  {info['buildings']}")
    if info.get("points"):
        lines.append(f"  points     {info['points']} (of the buildings)")
    else:
        lines += [f"  polygons   {info['polygons']}", f"  triangles  {info['triangles']}"]
    if info["bbox"]:
        b = info["bbox"]
        digits = 7 if crs and georef_is_degrees(info) else 3
        lines.append(
            "  bbox       "
            + " ".join(f"{x:.{digits}f}" for x in b[:3])
            + "  ..  "
            + " ".join(f"{x:.{digits}f}" for x in b[3:])
        )
    if info["truth_classes"]:
        lines.append("  classes    " + ", ".join(f"{k} {v}" for k, v in info["truth_classes"].items()))
    lines.append(f"  skipped    {info['skipped']} degenerate polygon(s)")
    for pid, reason in info["skipped_polygons"][:5]:
        lines.append(f"             {pid}: {reason}")
    if info.get("failed"):
        lines.append(f"  failed     {len(info['failed'])} building(s) / line(s) could not be read and were left out")
        for what, why in info["failed"][:5]:
            lines.append(f"             {what}: {why}")
    if info.get("skipped_geometries"):
        lines.append(
            f"             {info['skipped_geometries']} duplicate geometr"
            f"{'y' if info['skipped_geometries'] == 1 else 'ies'} (same surfaces at the same LoD)"
        )
        for row in info["skipped_geometry_list"][:5]:
            lines.append("             " + ": ".join(row))
    return "\n".join(lines)


def georef_is_degrees(info: dict) -> bool:
    b = info["bbox"]
    return bool(info.get("metric_crs")) and all(abs(x) <= 360 for x in (b[0], b[1], b[3], b[4]))
