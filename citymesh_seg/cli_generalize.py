"""``citymesh-seg generalize INPUT... -o OUT --to lod1|lod0|facets|simplified``: derived
models; ``citymesh-seg validate FILE... [--json]``: their geometric problems (``validate.py``).

``--to`` (``generalize.derive``): ``lod1`` every building's LoD1 block (its footprint
extruded from the ground to the roof height of ``--height``, a closed Solid with
Roof / Wall / Ground surfaces); ``lod0`` its footprint and roof edge; ``facets`` a
polygon per planar facet of one class; ``simplified`` the facets with near-coplanar
neighbours merged and small ones dropped (``--angle``, ``--min-area``). Facets are
made from the file's own classes when every face has one, else from ``--method``
(default: the package's). Written by OUT's suffix: CityGML / CityJSON as the models
(a Solid where the shell is closed), GIS layers as one feature per thematic surface
and class (``generalize.as_result``). Streamed building by building; a building that
fails is listed on stderr and the rest is written (exit 1).
"""

from __future__ import annotations

import sys
import time

#: outputs written as city models (the blocks themselves); the others get Segmentations
MODEL_SUFFIXES = (".gml", ".citygml", ".xml", ".json", ".jsonl", ".dae")


def add_parser(sub) -> None:
    from .generalize_params import ANGLE, MAX_DISTANCE, MIN_AREA, TARGETS

    g = sub.add_parser("generalize", help="derive LoD1 / LoD0 / facet / simplified models of buildings")
    g.add_argument("inputs", nargs="+", metavar="INPUT", help="files or folders")
    g.add_argument("-o", "--output", required=True, metavar="OUT", help="output file: .gml .city.json .gpkg ...")
    g.add_argument(
        "--to",
        default="lod1",
        choices=TARGETS,
        help="lod1: blocks (closed solids); lod0: footprint + roof edge; facets: a planar polygon per "
        "facet of one class; simplified: facets with near-coplanar neighbours merged and small ones "
        "dropped (default lod1)",
    )
    g.add_argument(
        "--angle",
        type=float,
        default=ANGLE,
        help=f"simplified: merge facets within this angle, degrees (default {ANGLE:g})",
    )
    g.add_argument(
        "--min-area",
        type=float,
        default=MIN_AREA,
        help=f"simplified: facets below this area (m²) join a neighbour (default {MIN_AREA:g})",
    )
    g.add_argument(
        "--max-distance",
        type=float,
        default=MAX_DISTANCE,
        help=f"simplified: no point moves farther than this (m) (default {MAX_DISTANCE:g})",
    )
    g.add_argument(
        "--method",
        help="facets / simplified of files without classes: the segmentation method (default: the package's)",
    )
    g.add_argument(
        "--height",
        default="roof_p70",
        help="LoD1 roof height rule: max, median, min or roof_pNN, the area-weighted NNth percentile "
        "of the roof surfaces' heights (default roof_p70, as the 3D BAG's LoD1.2)",
    )
    g.add_argument("--lod", help="LoD to read (default: the highest)")
    g.add_argument("--crs", help="CRS of inputs without one")
    g.set_defaults(func=cmd_generalize)
    v = sub.add_parser("validate", help="report geometric problems per building and polygon (ISO 19107 codes)")
    v.add_argument("inputs", nargs="+", metavar="FILE", help="files or folders")
    v.add_argument("--json", action="store_true", help="one JSON object per problem")
    v.add_argument("--lod", help="LoD to read (default: the highest)")
    v.add_argument("--crs", help="CRS of inputs without one")
    v.set_defaults(func=cmd_validate)


def cmd_validate(args) -> int:
    """Every problem of every building (``validate.validate_mesh``); exit 1 when any."""
    import json

    import citymesh_seg as cms

    from .errors import CityMeshError
    from .inputs import expand_paths_found
    from .validate import validate_mesh

    opts = {k: v for k, v in (("lod", _lod(args.lod)), ("crs", args.crs)) if v is not None}
    n_b = n_p = 0
    unread = 0
    for path, _ in expand_paths_found(args.inputs):
        try:
            for m in cms.read(path, **opts):
                n_b += 1
                for p in validate_mesh(m):
                    n_p += 1
                    row = {"file": path, **p._asdict()}
                    print(
                        json.dumps(row)
                        if args.json
                        else f"{path}: {p.building}: {p.polygon or '(shell)'}: {p.code} {p.name}: {p.detail}"
                    )
        except CityMeshError as exc:
            unread += 1
            print(f"error: {exc}", file=sys.stderr)
    summary = f"{n_b} buildings, {n_p} problems" + (f", {unread} files not read" if unread else "")
    print(json.dumps({"summary": {"buildings": n_b, "problems": n_p, "unread": unread}}) if args.json else summary)
    return 1 if n_p or unread else 0


def cmd_generalize(args) -> int:
    import citymesh_seg as cms

    from .errors import CityMeshError
    from .generalize import as_result, derive
    from .inputs import expand_paths_found
    from .lod1 import height_rule

    try:
        height_rule(args.height)
        if not 0 <= args.angle < 90 or args.min_area < 0 or args.max_distance < 0:
            raise ValueError("--angle in [0, 90), --min-area and --max-distance >= 0")
        if args.method is not None:
            cms.get_segmenter(args.method)
    except (ValueError, KeyError) as exc:
        print(f"citymesh-seg generalize: error: {exc}", file=sys.stderr)
        return 2
    t0 = time.perf_counter()
    as_model = args.output.lower().endswith(MODEL_SUFFIXES)
    opts = {k: v for k, v in (("lod", _lod(args.lod)), ("crs", args.crs)) if v is not None}
    kw = dict(
        height=args.height, angle=args.angle, min_area=args.min_area, max_distance=args.max_distance, method=args.method
    )
    failed, n = [], 0
    try:
        with cms.open_writer(args.output) as sink:
            for path, _ in expand_paths_found(args.inputs):
                try:
                    for m in cms.read(path, **opts):
                        try:
                            model = derive(m, args.to, **kw)
                        except ValueError as exc:
                            failed.append(f"{path}: {m.id}: {exc}")
                            continue
                        sink.write([model if as_model else as_result(model, f"generalize {args.to}")])
                        n += 1
                except CityMeshError as exc:
                    failed.append(str(exc))
    except (CityMeshError, ValueError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 1
    what = {"lod1": f"LoD1 blocks ({args.height})", "lod0": "LoD0 outlines"}.get(args.to, f"{args.to} models")
    print(f"{n} {what}, {time.perf_counter() - t0:.1f} s -> {args.output}")
    for f in failed:
        print(f"failed: {f}", file=sys.stderr)
    return 1 if failed or not n else 0


def _lod(text):
    if text is None:
        return None
    try:
        return int(text)
    except ValueError:
        return text
