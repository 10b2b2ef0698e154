"""The ``citymesh-seg`` command.

    citymesh-seg info PATH... [--json] [--lod N] [--crs CRS]
    citymesh-seg segment INPUT... -o OUT [--method M] [--k K] [--level L] [--per P]
                         [--to-crs CRS] [--format F] [--lod N] [--seed S] [--png PNG]

PATH / INPUT may be a file or a folder (its readable files, recursively). A
file or building that cannot be read or segmented is reported on stderr with
the package's message and the others go on; the exit status is 1 if any
failed (the rest is written), 2 for usage errors.
"""

from __future__ import annotations

import argparse
import contextlib
import json
import logging
import os
import sys
import time
from pathlib import Path

from . import __version__
from .cli_output import add_output_flags, output_options
from .errors import CityMeshError

FORMATS = {
    "gpkg": ".gpkg",
    "geojson": ".geojson",
    "fgb": ".fgb",
    "citygml": ".gml",
    "gml": ".gml",
    "cityjson": ".city.json",
    "json": ".city.json",
    "cityjsonseq": ".city.jsonl",
    "dae": ".dae",
    "collada": ".dae",
    "seg": ".seg",
}


def _reader_options(args) -> dict:
    """The reader options the flags of ``args`` give (those its command has)."""
    opts = {}
    if getattr(args, "lod", None) is not None:
        opts["lod"] = args.lod
    if getattr(args, "crs", None):
        opts["crs"] = args.crs
    if getattr(args, "skip_missing", False):
        opts["missing"] = "skip"
    for name in ("footprints", "split", "point_classes"):  # point clouds (segment)
        if getattr(args, name, None) is not None:
            opts[name] = getattr(args, name)
    return opts


def _part_options(out, opts) -> dict | None:
    """``vector_stream.part_options`` of a layer output and its flags."""
    from .io.vector_stream import part_options

    return part_options(out, **{k: opts[k] for k in ("level", "to_crs", "attributes") if k in opts})


def _job(args, **extra):
    """The batch Job of a segmenting command's flags (method, K, per, seed, --param,
    reader options), with ``extra`` fields."""
    from . import batch

    return batch.Job(
        method=args.method,
        k=args.k,
        per=args.per,
        random_state=args.seed,
        params=_method_params(args.param),
        reader_options=_reader_options(args),
        **extra,
    )


#: --method's help: what runs when none is named, and a named method's preset
METHOD_HELP = (
    "segmentation method; default (no --method): kmeans++ with --param preset=building, "
    "the project's main method with outward normals beside the centroids and K chosen per "
    "building (twice its planar regions), which gives each segment one surface class. "
    "A named method runs its paper preset unless --param preset=... is given "
    "(--method kmeans++ alone: the paper's K = 5 on centroids)"
)


def _method_label(job) -> str:
    """``kmeans++ (preset=building)``: the method a job runs, with its preset if named."""
    preset = job.params.get("preset")
    return f"{job.method} (preset={preset})" if preset else job.method


def cmd_info(args) -> int:
    from .info import file_info, format_info
    from .inputs import expand_paths_found, skip_notice  # not api: it imports the GIS writers

    failed = 0
    for path, in_folder in expand_paths_found(args.paths):
        try:
            info = file_info(path, **_reader_options(args))
        except CityMeshError as exc:
            notice = skip_notice(path, exc) if in_folder else None
            if notice:
                print(notice, file=sys.stderr)
                continue
            failed += 1
            print(f"error: {exc}", file=sys.stderr)
            continue
        if args.json:
            print(json.dumps(info), flush=True)
        else:
            print(format_info(info), flush=True)
    return 1 if failed else 0


class ProgressBar:
    """The package's progress callback drawn on stderr: bar, percent, elapsed time,
    current step (redrawn in place on a terminal, a line every 5 s otherwise)."""

    def __init__(self, stream=sys.stderr):
        self.stream = stream
        self.t0 = time.perf_counter()
        self.tty = stream.isatty()
        self._last = -1.0

    def __call__(self, fraction: float, message: str) -> bool:
        now = time.perf_counter()
        if (self.tty and now - self._last < 0.1) or (not self.tty and fraction < 1 and now - self._last < 5):
            return True
        self._last = now
        width = 30
        fill = int(width * fraction)
        line = f"[{'#' * fill}{'.' * (width - fill)}] {100 * fraction:3.0f}% {now - self.t0:6.1f} s  {message}"
        self.stream.write(("\r" + line[:120].ljust(120)) if self.tty else line + "\n")
        self.stream.flush()
        return True

    def close(self):
        if self.tty:
            self.stream.write("\n")


#: ``io.vector_columns.LEVELS``, written out so that ``--help`` imports no GIS library (a test compares them)
LEVELS = ["segment", "polygon", "face", "point"]


def _classes(text: str) -> tuple:
    try:
        return tuple(int(c) for c in text.split(",") if c.strip())
    except ValueError:
        raise argparse.ArgumentTypeError(f"--point-classes takes integers separated by commas, got {text!r}") from None


def _jobs(text: str) -> int:
    n = int(text)
    if n < 1:
        raise argparse.ArgumentTypeError(f"--jobs must be >= 1, got {n}")
    return n


def _method_params(items) -> dict:
    """``KEY=VALUE`` strings to parameters (VALUE read as JSON when it parses: 5, 0.5, true)."""
    out = {}
    for item in items or []:
        key, sep, value = item.partition("=")
        if not sep or not key:
            raise SystemExit(f"citymesh-seg segment: error: --param {item!r}: use KEY=VALUE, e.g. preset=building")
        try:
            out[key] = json.loads(value)
        except ValueError:
            out[key] = value
    return out


def cmd_segment(args) -> int:
    from . import batch

    if args.scheduler is None:
        # first of all: the pool's forkserver imports what the workers need while this
        # process imports its own (numpy, pyproj, the writers) and checks the output
        try:
            batch.start_workers(args.inputs, _job(args), args.jobs)
        except (ValueError, SystemExit):  # a bad method or --param: reported below, in order
            pass
    from . import io as cio
    from .api import expand_paths
    from .batch_parts import Tally, written
    from .failures import write_errors
    from .georef import as_crs
    from .io.atomic import check_output_path, temp_folder

    out = args.output
    if args.format:
        suffix = FORMATS[args.format]
        if not out.lower().endswith(suffix):
            out += suffix
    try:
        writer = cio.writer_for(out)
    except CityMeshError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    opts, wrong = output_options(args, writer)
    if wrong:
        print(f"error: {wrong}", file=sys.stderr)
        return 2
    inputs = expand_paths(args.inputs)
    if os.path.abspath(out) in inputs:
        print(f"error: {out}: is also an input; refusing to overwrite it", file=sys.stderr)
        return 2
    # everything about the output is checked before anything is read
    try:
        check_output_path(out, inputs)
        if args.to_crs:
            as_crs(args.to_crs, name="--to-crs")
    except CityMeshError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    t0 = time.perf_counter()
    bar = ProgressBar()
    layered = writer.format in ("GeoPackage", "GeoJSON", "FlatGeobuf")
    job = _job(
        args,
        # the workers make the GIS features, at the level the writer will use (its default too),
        # and write them to part files the output appends (not for --png: it needs the buildings)
        layer_level=(args.level or "segment") if layered else None,
        layer_part=_part_options(out, opts) if layered and not args.png else None,
    )
    try:
        job.check()
    except ValueError as exc:  # unknown method parameter or reader option: nothing was read
        print(f"error: {exc}", file=sys.stderr)
        return 2
    # buildings are written as they come; nothing segmented: OUT is still written,
    # valid and empty, so that an earlier run's file never stands in for this run's
    # result (and the exit status is 1)
    from .resume import Parts

    parts = Parts(f"{out}.parts", job) if args.resume else None
    failures: list = []
    keep = [] if args.png else None  # the picture needs every building
    tally = Tally()
    try:
        with contextlib.ExitStack() as stack:
            sink = stack.enter_context(cio.open_writer(out, **opts))
            parts_dir = f"{out}.parts" if args.scheduler or parts is not None else None
            if parts_dir is None and job.layer_part is not None and args.jobs != 1:
                parts_dir = stack.enter_context(temp_folder(out))  # the workers' parts, then gone
            chunks = batch.run(
                args.inputs,
                job,
                jobs=args.jobs,
                progress=bar,
                scheduler=args.scheduler,
                parts_dir=parts_dir,
                resume=parts,
            )
            stack.callback(chunks.close)  # on an error: the pool stops before its parts folder goes
            for item in written(chunks, sink, job, keep_parts=parts is not None):
                if isinstance(item, Tally):  # a chunk a worker wrote: in the output now
                    tally.update(item)
                    continue
                if isinstance(item, batch.Failure):
                    failures.append(item)
                    continue
                sink.write([item])
                tally.add(item)
                if keep is not None and getattr(item, "facets", item) is not None:
                    keep.append(getattr(item, "facets", item))
            if hasattr(sink, "add_failures"):  # a GeoPackage: its "errors" layer
                sink.add_failures(failures)
        errors_csv = (
            f"{out} (layer errors)" if failures and hasattr(sink, "add_failures") else write_errors(out, failures)
        )
    except CityMeshError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 1
    finally:
        bar.close()
    if parts is not None:  # the output is in place: the kept chunks are done with
        parts.clear()
    if keep:
        from .render import render_classes

        render_classes(keep, args.png, title=f"{_method_label(job)}: classes")
    n_done, areas = tally.buildings, tally.areas
    total_area = sum(areas.values()) or 1.0
    counts = [f"{tally.faces} faces"] if tally.faces or not tally.points else []
    counts += [f"{tally.points} points"] if tally.points else []
    print(
        f"{n_done} buildings segmented ({_method_label(job)}), {', '.join(counts)}, "
        f"{time.perf_counter() - t0:.1f} s -> {out}" + (f" and {args.png}" if keep else "")
    )
    for c, a in sorted(areas.items(), key=lambda kv: -kv[1]):
        print(f"  {c:<20} {a:12.1f} m2  {100 * a / total_area:5.1f} %")
    failures = [f.as_pair() for f in failures]
    if errors_csv:
        print(f"{len(failures)} failed: listed in {errors_csv}", file=sys.stderr)
    for what, why in failures:
        # the package's messages start with the file already
        print(
            f"failed: {why}" if why.startswith(str(what).split(": ")[0]) else f"failed: {what}: {why}", file=sys.stderr
        )
    if not n_done:
        print(f"error: no building was segmented; {out} was written empty", file=sys.stderr)
        return 1
    return 1 if failures else 0


#: columns of the evaluate table, where the rows have them
_EVAL_COLUMNS = (
    ("faces", "d"),
    ("segments", "d"),
    ("rand_index_error", ".3f"),
    ("hamming", ".3f"),
    ("cut_discrepancy", ".3f"),
    ("gce", ".3f"),
    ("lce", ".3f"),
    ("accuracy", ".4f"),
    ("voted_accuracy", ".4f"),
    ("instance_rand_index_error", ".3f"),
    ("split_surfaces", "d"),
    ("merged_segments", "d"),
)


def cmd_evaluate(args) -> int:
    """Segment each input and score it against its own truth (``scoring``)."""
    from . import batch
    from .scoring import score, summary

    if args.truth is not None and not os.path.isdir(args.truth):
        print(f"error: --truth {args.truth}: not a folder (SEGDIR/<mesh id>/*.seg)", file=sys.stderr)
        return 2
    job = _job(args)
    try:
        job.check()
    except ValueError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    rows, failed, clouds = [], 0, 0
    for item in batch.iter_buildings(batch.run(args.inputs, job, jobs=args.jobs)):
        if isinstance(item, batch.Failure):
            failed += 1
            print(f"failed: {item.file}: {item.building_id or ''} {item.message}", file=sys.stderr)
            continue
        if not hasattr(item, "mesh"):  # a point cloud's building: no truth to score against
            clouds += 1
            continue
        row = score(item, args.truth)
        rows.append(row)
        if args.json:
            print(json.dumps(row, default=float), flush=True)
    total = summary(rows)
    if args.json:
        print(json.dumps({"summary": total}, default=float))
    else:
        cols = [(c, f) for c, f in _EVAL_COLUMNS if any(c in r for r in rows)]
        print("building".ljust(28) + "".join(f"{c[:12]:>13}" for c, _ in cols))
        for r in rows:
            cells = "".join(f"{format(r[c], f) if c in r else '-':>13}" for c, f in cols)
            print(f"{r['building_id'][:27]:<28}{cells}")
        cells = "".join(f"{format(total[c], '.3f' if f == 'd' else f) if c in total else '-':>13}" for c, f in cols)
        print(f"{'mean (' + str(len(rows)) + ')':<28}{cells}")
    if clouds:
        print(f"{clouds} point cloud building(s) not scored: no truth per point", file=sys.stderr)
    if not rows:
        print("error: nothing was scored", file=sys.stderr)
        return 1
    return 1 if failed else 0


def cmd_compare(args) -> int:
    """Every method (and preset) on the same inputs, scored, written as a report."""
    from .compare import run_compare

    if args.truth is not None and not os.path.isdir(args.truth):
        print(f"error: --truth {args.truth}: not a folder (SEGDIR/<mesh id>/*.seg)", file=sys.stderr)
        return 2
    methods = None if args.methods == "all" else [m.strip() for m in args.methods.split(",") if m.strip()]
    bar = ProgressBar()
    try:
        summaries = run_compare(
            args.inputs,
            args.output,
            methods=methods,
            truth_dir=args.truth,
            k_from_truth=args.k_from_truth,
            jobs=args.jobs,
            seed=args.seed,
            pictures=args.pictures,
            progress=bar,
        )
    except (ValueError, CityMeshError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    finally:
        bar.close()
    print((Path(args.output) / "report.md").read_text(encoding="utf-8"))
    print(f"report: {Path(args.output) / 'report.html'}")
    return 0 if any(s.get("buildings") for s in summaries.values()) else 1


def cmd_sample_data(args) -> int:
    from .sample_data import neighbourhood, write

    meshes = neighbourhood()
    for path in write(meshes, args.outdir):
        print(path)
    return 0


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="citymesh-seg", description="Segment 3D building models into roofs, walls and ground."
    )
    p.add_argument("--version", action="version", version=f"%(prog)s {__version__}")
    p.add_argument("-v", "--verbose", action="count", default=0, help="more log output (-vv for debug)")
    sub = p.add_subparsers(dest="command", required=True)
    i = sub.add_parser("info", help="summarize input files (format, CRS, buildings, polygons, classes)")
    i.add_argument("paths", nargs="+", metavar="PATH", help="files or folders")
    i.add_argument("--json", action="store_true", help="one JSON object per file")
    i.add_argument("--lod", type=int, help="CityGML LoD to read (default: the highest of each building)")
    i.add_argument("--crs", help="CRS to assume instead of the file's (e.g. EPSG:25832)")
    i.add_argument(
        "--skip-missing",
        action="store_true",
        help="KML/KMZ: read the models that exist when some linked .dae files are missing",
    )
    i.set_defaults(func=cmd_info)

    from .segment import available_methods

    sg = sub.add_parser("segment", help="segment buildings, classify roof/wall/ground, export")
    sg.add_argument("inputs", nargs="+", metavar="INPUT", help="files or folders")
    sg.add_argument(
        "-o", "--output", required=True, metavar="OUT", help="output file: .gpkg .geojson .fgb .gml .city.json .seg"
    )
    sg.add_argument("--method", default=None, choices=available_methods(), help=METHOD_HELP)
    sg.add_argument("--k", type=int, help="number of segments (default: the method's)")
    sg.add_argument(
        "--level",
        choices=LEVELS,
        help="GIS layers: one feature per segment (default), source polygon piece or face; "
        "point clouds: per segment (the roof facets and wall polygons, default) or per point (PointZ)",
    )
    sg.add_argument(
        "--per", default="face", choices=["face", "segment"], help="class per face, or area-weighted vote per segment"
    )
    sg.add_argument(
        "--to-crs",
        help="CRS of the output (default: the input's; inputs in several CRSs "
        "are written in the first file's, with a warning)",
    )
    sg.add_argument("--format", choices=sorted(FORMATS), help="output format (default: from OUT's suffix)")
    add_output_flags(sg)
    sg.add_argument("--lod", type=int, help="CityGML LoD to read")
    sg.add_argument("--crs", help="CRS to assume instead of the file's")
    sg.add_argument(
        "--skip-missing",
        action="store_true",
        help="KML/KMZ: segment the models that exist when some linked .dae files are missing",
    )
    sg.add_argument(
        "--footprints",
        metavar="FILE",
        help="point clouds: building footprints (any vector file, e.g. a GeoPackage or the BGT SpatiaLite); "
        "each footprint's points are one building, its id the footprint's",
    )
    sg.add_argument(
        "--split",
        choices=["footprints", "dbscan", "point_source_id", "none"],
        help="point clouds: how points become buildings (default: footprints when given, else DBSCAN "
        "for LAS files with building points (class 6), else one cloud)",
    )
    sg.add_argument(
        "--point-classes",
        type=_classes,
        metavar="C,C",
        help="point clouds: ASPRS classes of building points (default 6 where the file has them, else all)",
    )
    sg.add_argument("--seed", type=int, default=0, help="random seed (default 0: reproducible)")
    sg.add_argument(
        "-j",
        "--jobs",
        type=_jobs,
        default=None,
        metavar="N",
        help="worker processes (default: the number of cores; 1: in this process). "
        "Large CityGML files are cut into ranges of buildings; the output is "
        "the same for every N",
    )
    sg.add_argument(
        "--resume",
        action="store_true",
        help="keep each finished chunk in OUT.parts/; the same command run again after an "
        "interruption skips the chunks whose input is unchanged",
    )
    sg.add_argument(
        "--scheduler",
        metavar="ADDRESS",
        help="run on an existing Dask distributed cluster (e.g. tcp://10.0.0.5:8786); "
        "its workers must see the output's folder (parts are left in OUT.parts/)",
    )
    sg.add_argument("--png", help="also write a picture of the buildings coloured by class")
    sg.add_argument(
        "--param",
        action="append",
        metavar="KEY=VALUE",
        help="a parameter of the method, e.g. --param preset=building --param angle_tol=3 (repeatable)",
    )
    sg.set_defaults(func=cmd_segment)

    ev = sub.add_parser(
        "evaluate",
        help="segment each input and score it against its own truth (semantic surfaces, or --truth SEGDIR)",
    )
    ev.add_argument("inputs", nargs="+", metavar="INPUT", help="files or folders")
    ev.add_argument("--method", default=None, choices=available_methods(), help=METHOD_HELP)
    ev.add_argument("--k", type=int, help="number of segments (default: the method's)")
    ev.add_argument("--per", default="face", choices=["face", "segment"], help="class per face or per segment")
    ev.add_argument("--param", action="append", metavar="KEY=VALUE", help="a parameter of the method (repeatable)")
    ev.add_argument(
        "--truth",
        metavar="SEGDIR",
        help="human segmentations laid out as the Princeton benchmark: SEGDIR/<input's file stem>/*.seg",
    )
    ev.add_argument("--json", action="store_true", help='one JSON object per building, then {"summary": {...}}')
    ev.add_argument("--lod", type=int, help="CityGML LoD to read")
    ev.add_argument("--crs", help="CRS to assume instead of the file's")
    ev.add_argument("--seed", type=int, default=0, help="random seed (default 0)")
    ev.add_argument("-j", "--jobs", type=_jobs, default=None, metavar="N", help="worker processes (default: cores)")
    ev.set_defaults(func=cmd_evaluate)

    cp = sub.add_parser("compare", help="every method and preset on the same inputs: report.md / .csv / .html, plots")
    cp.add_argument("inputs", nargs="+", metavar="INPUT", help="files or folders")
    cp.add_argument("-o", "--output", required=True, metavar="REPORT_DIR", help="folder of the report")
    cp.add_argument("--methods", default="all", help="all (default) or M,M,... (each with its presets)")
    cp.add_argument("--truth", metavar="SEGDIR", help="human segmentations: SEGDIR/<input's file stem>/*.seg")
    cp.add_argument(
        "--k-from-truth",
        action="store_true",
        help="methods that take K get the segments of each mesh's first human segmentation (the benchmark's k given)",
    )
    cp.add_argument("--pictures", type=int, default=3, help="buildings drawn per method (default 3)")
    cp.add_argument("--seed", type=int, default=0, help="random seed (default 0)")
    cp.add_argument("-j", "--jobs", type=_jobs, default=None, metavar="N", help="worker processes (default: cores)")
    cp.set_defaults(func=cmd_compare)

    from .cli_generalize import add_parser as add_generalize

    add_generalize(sub)
    sd = sub.add_parser("sample-data", help="write the sample neighbourhood (CityGML, CityJSON, Collada) into a folder")
    sd.add_argument("outdir", metavar="DIR", help="folder to write neighbourhood.gml, .city.json and .dae into")
    sd.set_defaults(func=cmd_sample_data)
    return p


def _terminate(signum, frame):
    """SIGTERM as SystemExit: a write in progress removes its temporary file."""
    raise SystemExit(128 + signum)


def main(argv=None) -> int:
    import signal
    import threading

    args = build_parser().parse_args(argv)
    level = [logging.WARNING, logging.INFO, logging.DEBUG][min(args.verbose, 2)]
    logging.basicConfig(level=level, format="%(levelname)s %(name)s: %(message)s")
    main_thread = threading.current_thread() is threading.main_thread()
    previous = signal.signal(signal.SIGTERM, _terminate) if main_thread else None
    try:
        return args.func(args)
    finally:
        if main_thread:
            signal.signal(signal.SIGTERM, previous)


if __name__ == "__main__":
    sys.exit(main())
