"""What the CityMesh Seg algorithms share: input files, method, progress, errors.

citymesh_seg is imported inside the methods only, so that the provider and its
algorithms load (and say what is missing) when the package or one of its
dependencies is not installed in QGIS's Python.
"""

from __future__ import annotations

import os
import time

from qgis.core import (
    QgsProcessing,
    QgsProcessingAlgorithm,
    QgsProcessingException,
    QgsProcessingParameterBoolean,
    QgsProcessingParameterCrs,
    QgsProcessingParameterDefinition,
    QgsProcessingParameterEnum,
    QgsProcessingParameterFile,
    QgsProcessingParameterMultipleLayers,
    QgsProcessingParameterNumber,
    QgsProcessingParameterString,
)
from qgis.PyQt.QtCore import QCoreApplication
from qgis.PyQt.QtGui import QIcon

from .. import deps

ICON = os.path.join(os.path.dirname(os.path.dirname(__file__)), "icon.png")

#: used for the METHOD enum when citymesh_seg cannot be imported (the algorithm
#: then refuses to run and says what is missing)
FALLBACK_METHODS = ("kmeans++",)
DEFAULT_METHOD = "kmeans++"
#: the PRESET enum: the building presets (the default) or the published methods' own
PRESETS = ("building", "paper")
INPUT_FORMATS = (
    "CityGML (.gml .citygml .xml), CityJSON (.json .city.json .jsonl), Collada (.dae), KML/KMZ, OBJ/PLY/OFF/STL; "
    "point clouds LAS/LAZ, PLY, PCD, XYZ (one building per file, or split by DBSCAN: roof facets and walls)"
)


#: the METHOD enum's order: saved models and scripts store the index, so these keep their
#: places and a method the registry adds later is appended after them (a test pins it)
METHOD_ORDER = ("kmeans++", "planar", "sharp-vertex", "spectral")


def methods() -> tuple[str, ...]:
    """Method names: :data:`METHOD_ORDER` first, then the registry's others in its order
    (fallback when the package cannot be imported)."""
    try:
        from citymesh_seg.api import available_methods

        have = tuple(available_methods())
    except ImportError:
        return FALLBACK_METHODS
    return tuple(m for m in METHOD_ORDER if m in have) + tuple(m for m in have if m not in METHOD_ORDER) or (
        FALLBACK_METHODS
    )


def param_name(method: str, name: str) -> str:
    """The Processing parameter of ``method``'s own parameter ``name``: ``SPECTRAL__MU``."""
    import re

    return f"{re.sub(r'[^A-Za-z0-9]+', '_', method).strip('_').upper()}__{name.upper()}"


def declared_parameters(method: str) -> list[dict]:
    """The package's declared parameters of ``method`` (``api.method_parameters``), [] when
    the package cannot be imported."""
    try:
        from citymesh_seg.api import method_parameters
    except ImportError:
        return []
    return method_parameters(method)


def default_jobs() -> int:
    """Worker processes by default: the usable cores less one (QGIS keeps one), at least 1."""
    try:
        n = len(os.sched_getaffinity(0))
    except AttributeError:  # not Linux
        n = os.cpu_count() or 1
    return max(n - 1, 1)


def tr(text: str) -> str:
    return QCoreApplication.translate("CityMeshSeg", text)


class ProgressBridge:
    """The package's ``progress(fraction, message) -> bool`` on a QgsProcessingFeedback.

    Fraction -> ``setProgress`` (percent, mapped into [start, end]). The
    per-building messages (``building i: id (file)``) and the summaries (``read ...``,
    ``... buildings segmented ...``) -> ``pushInfo``; the messages from inside a
    reader or a segmentation -> ``pushDebugInfo``, and at most every
    ``text_interval`` seconds ``setProgressText`` (the dialog's label). Returns
    False once the user canceled, which stops the package (``Cancelled``)
    between buildings and inside a segmentation.
    """

    text_interval = 0.5

    def __init__(self, feedback, start: float = 0.0, end: float = 100.0):
        self.feedback = feedback
        self.start, self.end = start, end
        self._last_text = float("-inf")

    def __call__(self, fraction: float, message: str) -> bool:
        fb = self.feedback
        if fb is None:
            return True
        fb.setProgress(self.start + (self.end - self.start) * float(fraction))
        if message:
            if message.startswith(("building ", "read ")) or " buildings segmented" in message:
                fb.pushInfo(message)
            else:
                fb.pushDebugInfo(message)
                now = time.monotonic()
                if now - self._last_text >= self.text_interval:
                    self._last_text = now
                    fb.setProgressText(message)
        return not fb.isCanceled()


def console_ticks() -> bool:
    """True in ``qgis_process run`` with text output, whose feedback prints progress as
    ticks (``0...10...20``) on a line of their own without ending it."""
    from qgis.core import QgsApplication

    args = QgsApplication.arguments()
    json_in = len(args) >= 4 and args[1:2] == ["run"] and args[3] == "-"
    return QgsApplication.platform() == "qgis_process" and "--json" not in args and not json_in


class LineFeedback:
    """The feedback of ``qgis_process`` with every message on a line of its own: its
    progress ticks (one per 2.5 %, "done" at 100 %) leave the line open, so a message
    printed after a tick starts with a line break. Everything else is the feedback's."""

    def __init__(self, feedback):
        self._fb = feedback
        self._last = -1  # qgis_process's last tick printed
        self._progress = 0.0  # QgsFeedback signals a change only (it starts at 0)
        self._open = False

    def setProgress(self, progress):
        progress = float(progress)
        if progress != self._progress:
            self._progress = progress
            tick = min(40, max(0, int(progress * 0.4)))
            if tick > self._last:
                self._last, self._open = tick, tick < 40
        self._fb.setProgress(progress)

    def _line(self, text):
        if self._open:
            self._open = False
            return "\n" + text
        return text

    def pushInfo(self, text):
        self._fb.pushInfo(self._line(text))

    def pushDebugInfo(self, text):
        self._fb.pushDebugInfo(self._line(text))

    def pushWarning(self, text):
        self._fb.pushWarning(self._line(text))

    def pushCommandInfo(self, text):
        self._fb.pushCommandInfo(self._line(text))

    def pushConsoleInfo(self, text):
        self._fb.pushConsoleInfo(self._line(text))

    def setProgressText(self, text):
        self._fb.setProgressText(self._line(text))

    def reportError(self, text, fatal=False):
        self._fb.reportError(text, fatal)  # stderr: its own stream

    def __getattr__(self, name):
        return getattr(self._fb, name)


class CityMeshAlgorithm(QgsProcessingAlgorithm):
    """Base class: parameter helpers, dependency check, error conversion."""

    INPUT = "INPUT"
    METHOD = "METHOD"
    K = "K"
    LOD = "LOD"
    TARGET_CRS = "TARGET_CRS"
    PER = "PER"
    SEED = "SEED"
    JOBS = "JOBS"
    INPUT_CRS = "INPUT_CRS"
    FOOTPRINTS = "FOOTPRINTS"
    PRESET = "PRESET"
    SKIP_MISSING = "SKIP_MISSING"
    PER_OPTIONS = ("face", "segment")

    def createInstance(self):
        return type(self)()

    def group(self):
        return ""

    def groupId(self):
        return ""

    def icon(self):
        return QIcon(ICON)

    def flags(self):
        return super().flags() | QgsProcessingAlgorithm.FlagCanCancel

    def tr(self, text):
        return tr(text)

    # ----------------------------------------------------------- parameters
    def add_files_parameter(self, optional: bool = False):
        """INPUT: one or more building model files (``optional``: none when another input is given)."""
        inp = QgsProcessingParameterMultipleLayers(
            self.INPUT, self.tr("Building model files"), QgsProcessing.TypeFile, optional=optional
        )
        if not optional:
            inp.setMinimumNumberInputs(1)
        inp.setHelp(self.tr(f"One or more files: {INPUT_FORMATS}"))
        self.addParameter(inp)

    def jobs_parameter(self) -> QgsProcessingParameterNumber:
        """JOBS: worker processes (default the cores less one), not yet added."""
        jobs = QgsProcessingParameterNumber(
            self.JOBS,
            self.tr("Worker processes (1: in QGIS's process)"),
            QgsProcessingParameterNumber.Integer,
            defaultValue=default_jobs(),
            minValue=1,
        )
        jobs.setHelp(
            self.tr(
                "Files, and large CityGML files cut into ranges of buildings, are segmented "
                "by this many worker processes; the result is the same for any number. "
                "Default: the cores less one, so QGIS stays responsive."
            )
        )
        return jobs

    def add_input_parameters(self, optional_files: bool = False):
        self.add_files_parameter(optional_files)
        self._methods = methods()
        default = self._methods.index(DEFAULT_METHOD) if DEFAULT_METHOD in self._methods else 0
        method = QgsProcessingParameterEnum(
            self.METHOD, self.tr("Segmentation method"), options=list(self._methods), defaultValue=default
        )
        method.setHelp(
            self.tr(
                "kmeans++ (default): K-means++ on the triangle centroids, the project's main method; "
                "planar: region growing of planar facets; spectral: recursive Normalized Cheeger Cut "
                "on a dihedral-angle affinity; sharp-vertex: hierarchical clustering of sharp vertices. "
                "Each runs its building preset unless the advanced Preset parameter says paper: by "
                "default kmeans++ therefore clusters the centroids with their outward normals and "
                "chooses K per building (twice its planar regions), so each segment is one surface "
                "and its class right (area accuracy 0.997 on the labelled test files, 0.67 with the "
                "paper's K = 5)."
            )
        )
        self.addParameter(method)
        k = QgsProcessingParameterNumber(
            self.K,
            self.tr("Number of segments (empty: the method's default)"),
            QgsProcessingParameterNumber.Integer,
            defaultValue=None,
            optional=True,
            minValue=1,
        )
        k.setHelp(
            self.tr(
                "K per building, used as given. Empty: kmeans++ building preset twice the planar regions "
                "(paper preset 5); spectral and sharp-vertex choose it from the data (the Cheeger cut's "
                "stopping rule, the largest jump of G(h)); planar has no K (its regions are what they are)."
            )
        )
        self.addParameter(k)
        lod = QgsProcessingParameterString(
            self.LOD,
            self.tr("LoD to read (e.g. 2, or 2.2 for CityJSON; empty: the highest)"),
            defaultValue=None,
            optional=True,
        )
        lod.setHelp(self.tr("The LoD whose geometry is read (CityGML 0-4, CityJSON '2.2' ...); empty: the highest."))
        self.addParameter(lod)

    def add_crs_parameter(self):
        crs = QgsProcessingParameterCrs(
            self.TARGET_CRS, self.tr("Target CRS (empty: the input's)"), defaultValue=None, optional=True
        )
        crs.setHelp(
            self.tr(
                "The output's CRS; empty: the first input's (others are reprojected to it, with a warning). "
                "Heights stay as read (a compound CRS's horizontal part names the layer)."
            )
        )
        self.addParameter(crs)

    def input_crs_parameter(self) -> QgsProcessingParameterCrs:
        """INPUT_CRS (``citymesh-seg --crs``; empty: the project's CRS for files without one), not yet added."""
        p = QgsProcessingParameterCrs(
            self.INPUT_CRS,
            self.tr("CRS of the inputs (empty: their own; the project's for those without one)"),
            defaultValue=None,
            optional=True,
        )
        p.setHelp(
            self.tr(
                "Every file is read in this CRS (citymesh-seg --crs): files that carry none (OBJ / PLY / OFF / "
                "STL, point clouds whose LAS header has none, such as the AHN tiles: EPSG:7415), and a file's "
                "own CRS is replaced by it, with a warning in the log. Empty: each file's own CRS, and the "
                "project's CRS (when projected) for files without one, with a warning in the log."
            )
        )
        return p

    def add_advanced_parameters(self):
        per = QgsProcessingParameterEnum(self.PER, self.tr("Class per"), options=list(self.PER_OPTIONS), defaultValue=0)
        per.setHelp(
            self.tr(
                "face (default): every face its own class from its normal and height; segment: the class "
                "of most of the segment's area for all its faces (with the building presets every segment "
                "is one surface, so both agree)."
            )
        )
        seed = QgsProcessingParameterNumber(
            self.SEED, self.tr("Random seed"), QgsProcessingParameterNumber.Integer, defaultValue=0
        )
        seed.setHelp(self.tr("Seed of the randomized methods (kmeans++, spectral): the same seed, the same result."))
        jobs = self.jobs_parameter()
        in_crs = self.input_crs_parameter()
        footprints = QgsProcessingParameterFile(
            self.FOOTPRINTS,
            self.tr("Building footprints for point clouds (empty: DBSCAN clusters)"),
            behavior=QgsProcessingParameterFile.File,
            optional=True,
        )
        footprints.setHelp(
            self.tr(
                "Point clouds of many buildings are split by these footprints (any vector file: "
                "GeoPackage, shapefile, the BGT SpatiaLite): each footprint's points are one "
                "building, with the footprint's id and columns. Without footprints the building "
                "points (ASPRS class 6) are split by DBSCAN (1 m, 10 points)."
            )
        )
        preset = QgsProcessingParameterEnum(
            self.PRESET, self.tr("Preset of the method"), options=list(PRESETS), defaultValue=0
        )
        preset.setHelp(
            self.tr(
                "building (default): the presets made for building models (kmeans++: outward "
                "normals beside the centroids, K twice the planar regions; spectral: creases as "
                "cheap cuts; sharp-vertex: segments cut along the creases). paper: the published "
                "methods' parameters, as citymesh-seg runs them when --method is named without "
                "--param preset=building (kmeans++: K = 5 on centroids). planar has no preset."
            )
        )
        skip = QgsProcessingParameterBoolean(
            self.SKIP_MISSING, self.tr("KML / KMZ: skip linked models that are missing"), False
        )
        skip.setHelp(
            self.tr(
                "A KML whose <Model> links a .dae that is not there fails by default (naming the "
                "Placemark); with this the models that exist are read (citymesh-seg --skip-missing)."
            )
        )
        for p in (per, seed, jobs, in_crs, footprints, preset, skip, *self.method_parameter_definitions()):
            p.setFlags(p.flags() | QgsProcessingParameterDefinition.FlagAdvanced)
            self.addParameter(p)

    def method_parameter_definitions(self) -> list:
        """One optional parameter per declared parameter of every method (the CLI's
        ``--param``), generated from the registry: a new method's options appear without
        editing the plugin. Empty: the method's own default (or its preset's)."""
        out = []
        for method in getattr(self, "_methods", None) or methods():
            for d in declared_parameters(method):
                label = self.tr(f"{method}: {d['name']} (empty: {d['default']!r})")
                key = param_name(method, d["name"])
                if d["kind"] in ("choice", "bool"):
                    opts = list(d["choices"]) if d["kind"] == "choice" else ["False", "True"]
                    p = QgsProcessingParameterEnum(key, label, options=opts, optional=True, defaultValue=None)
                else:
                    typ = (
                        QgsProcessingParameterNumber.Integer
                        if d["kind"] == "int"
                        else QgsProcessingParameterNumber.Double
                    )
                    p = QgsProcessingParameterNumber(key, label, typ, defaultValue=None, optional=True)
                    if d["low"] is not None:
                        p.setMinimum(d["low"])
                    if d["high"] is not None:
                        p.setMaximum(d["high"])
                p.setHelp(
                    self.tr(
                        f"{method}'s {d['name']} (citymesh-seg --method {method} --param {d['name']}=...): "
                        f"{d['help']}; default {d['default']!r}. Used only when METHOD is {method}."
                    )
                )
                out.append(p)
        return out

    # --------------------------------------------------------------- values
    def input_files(self, parameters, context) -> list[str]:
        files = [f for f in self.parameterAsFileList(parameters, self.INPUT, context) if f]
        if not files:
            raise QgsProcessingException(self.tr("No input file given"))
        return files

    def method(self, parameters, context) -> str:
        methods_ = getattr(self, "_methods", None) or methods()
        i = self.parameterAsEnum(parameters, self.METHOD, context)
        if not 0 <= i < len(methods_):
            raise QgsProcessingException(f"METHOD={i}: choose 0..{len(methods_) - 1} ({', '.join(methods_)})")
        return methods_[i]

    def method_params(self, method: str, parameters, context) -> dict:
        """The method's own parameters: ``preset`` for a method that declares one, and the
        generated ones (:meth:`method_parameter_definitions`) that were given."""
        from citymesh_seg.api import method_presets

        out = {}
        i = self.parameterAsEnum(parameters, self.PRESET, context) if parameters.get(self.PRESET) is not None else 0
        if 0 <= i < len(PRESETS) and PRESETS[i] in method_presets(method):
            out["preset"] = PRESETS[i]
        for d in declared_parameters(method):
            key = param_name(method, d["name"])
            if parameters.get(key) in (None, ""):
                continue
            if d["kind"] == "choice":
                out[d["name"]] = d["choices"][self.parameterAsEnum(parameters, key, context)]
            elif d["kind"] == "bool":
                out[d["name"]] = self.parameterAsEnum(parameters, key, context) == 1
            elif d["kind"] == "int":
                out[d["name"]] = self.parameterAsInt(parameters, key, context)
            else:
                out[d["name"]] = self.parameterAsDouble(parameters, key, context)
        return out

    def crs_options(self, parameters, context, feedback) -> dict:
        """``{"crs": INPUT_CRS}`` (every file read in it, as ``--crs``), or, when INPUT_CRS is
        empty, ``{"default_crs": the project's CRS}`` for the buildings of files without one
        (the package warns per file); {} without a valid project CRS."""
        from qgis.core import QgsProject

        crs = self.parameterAsCrs(parameters, self.INPUT_CRS, context)
        if crs.isValid():
            return {"crs": crs.authid() or crs.toWkt()}
        project = context.project() or QgsProject.instance()
        pc = project.crs() if project is not None else None
        if pc is None or not pc.isValid() or pc.isGeographic():
            return {}
        return {"default_crs": pc.authid() or pc.toWkt()}

    def reader_options(self, parameters, context) -> dict:
        """Reader options of the advanced parameters: point-cloud footprints, KML's missing models."""
        out = {}
        footprints = self.parameterAsFile(parameters, self.FOOTPRINTS, context)
        if footprints:
            out["footprints"] = footprints
        if parameters.get(self.SKIP_MISSING) is not None and self.parameterAsBoolean(
            parameters, self.SKIP_MISSING, context
        ):
            out["missing"] = "skip"
        return out

    def jobs(self, parameters, context) -> int:
        if parameters.get(self.JOBS) is None:
            return default_jobs()
        return max(self.parameterAsInt(parameters, self.JOBS, context), 1)

    def k(self, parameters, context):
        v = parameters.get(self.K)
        if v is None or v == "":
            return None
        return self.parameterAsInt(parameters, self.K, context)

    def lod(self, parameters, context):
        text = (self.parameterAsString(parameters, self.LOD, context) or "").strip()
        if not text:
            return None
        try:
            return int(text)
        except ValueError:
            return text

    def target_crs(self, parameters, context) -> str | None:
        """The TARGET_CRS as a string pyproj understands, or None (the input's)."""
        crs = self.parameterAsCrs(parameters, self.TARGET_CRS, context)
        if not crs.isValid():
            return None
        if crs.authid():
            return crs.authid()
        return crs.toWkt()

    def per(self, parameters, context) -> str:
        return self.PER_OPTIONS[self.parameterAsEnum(parameters, self.PER, context)]

    # ---------------------------------------------------------------- checks
    def canExecute(self):
        msg = deps.check(layers=self.needs_layers)
        return (not msg, msg)

    needs_layers = True

    def check_dependencies(self, files):
        msg = deps.check(files, layers=self.needs_layers)
        if msg:
            raise QgsProcessingException(msg)

    def segment(self, files, parameters, context, feedback, start=0.0, end=100.0):
        """segment_files over ``files`` with the algorithm's parameters: (results, failures)."""
        from citymesh_seg.api import Cancelled, CityMeshError, segment_files

        bridge = ProgressBridge(feedback, start, end)
        method = self.method(parameters, context)
        crs = self.crs_options(parameters, context, feedback)
        ropts = {**self.reader_options(parameters, context), **{k: v for k, v in crs.items() if k != "crs"}}
        params = self.method_params(method, parameters, context)
        feedback.pushInfo(
            f"segmenting {len(files)} file(s) with {method}"
            + (f" ({', '.join(f'{k}={v}' for k, v in params.items())})" if params else "")
        )
        try:
            results, failures = segment_files(
                files,
                method,
                k=self.k(parameters, context),
                per=self.per(parameters, context),
                lod=self.lod(parameters, context),
                random_state=self.parameterAsInt(parameters, self.SEED, context),
                progress=bridge,
                jobs=self.jobs(parameters, context),
                crs=crs.get("crs"),
                reader_options=ropts or None,
                **params,
            )
        except Cancelled:
            raise QgsProcessingException(self.tr("Canceled: nothing was written")) from None
        except (CityMeshError, ValueError) as exc:
            raise QgsProcessingException(str(exc)) from None
        for what, why in failures:
            feedback.reportError(f"failed: {why}" if why.startswith(str(what)) else f"failed: {what}: {why}", False)
        if not results:
            lod = self.lod(parameters, context)
            why = (
                "; ".join(w for _, w in failures)
                if failures
                else "the inputs hold none" + (f" at LoD {lod}" if lod is not None else "")
            )
            raise QgsProcessingException(self.tr("No building could be segmented") + f": {why}")
        return results, failures

    def run_guarded(self, func, *args):
        """Run ``func(*args)``; missing packages and package errors become QgsProcessingException.
        The last argument, the feedback, is given as a :class:`LineFeedback` in qgis_process."""
        if args and console_ticks():
            args = (*args[:-1], LineFeedback(args[-1]))
        try:
            return func(*args)
        except QgsProcessingException:
            raise
        except ImportError as exc:
            raise QgsProcessingException(deps.import_error_message(exc)) from None
