"""The output flags of ``citymesh-seg segment`` (``--attributes``, ``--citygml-version``,
``--facets`` / ``--triangles``, with ``--level`` and ``--to-crs`` defined beside the
others) and the writer options they give; kept apart so that ``cli.py`` stays small."""

from __future__ import annotations

#: the writer option each output flag sets (a flag whose writer option the output's
#: writer does not take is refused before anything is read)
OUTPUT_FLAGS = {
    "level": "--level",
    "version": "--citygml-version",
    "attributes": "--attributes",
    "to_crs": "--to-crs",
    "facets": "--facets / --triangles",
}


def add_output_flags(sg) -> None:
    """``--attributes``, ``--citygml-version`` and ``--facets`` / ``--triangles`` on the parser ``sg``."""
    sg.add_argument(
        "--attributes",
        action="store_true",
        help="GIS layers: add the input's attributes (CityGML / CityJSON) as columns",
    )
    sg.add_argument("--citygml-version", choices=["2.0", "3.0"], help="CityGML version of a .gml output (default 2.0)")
    g = sg.add_mutually_exclusive_group()
    g.add_argument(
        "--facets",
        dest="facets",
        action="store_const",
        const=True,
        help="CityGML / CityJSON from triangle soups (Collada, KML, OBJ ...): a polygon per planar facet "
        "of one class, a Solid where the shell is closed (the default)",
    )
    g.add_argument(
        "--triangles",
        dest="facets",
        action="store_const",
        const=False,
        help="CityGML / CityJSON from triangle soups: a polygon per triangle, as read",
    )


def output_options(args, writer):
    """The writer options the flags give, and the message for a flag the output's
    format does not take (or None)."""
    from . import io as cio

    given = {
        "level": args.level,
        "version": args.citygml_version,
        "attributes": True if args.attributes else None,
        "to_crs": args.to_crs,
        "facets": getattr(args, "facets", None),
    }
    given = {k: v for k, v in given.items() if v is not None}
    for name in given:
        if name not in writer.options:
            takes = sorted({w.format for w in cio.writers() if name in w.options})
            return None, (
                f"{OUTPUT_FLAGS[name]} does not apply to {writer.format} output ({args.output}); "
                f"it applies to: {', '.join(takes)}"
            )
    return given, None
