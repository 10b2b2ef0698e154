"""citymesh_seg:compare -- every method and preset on the same inputs, scored, as an HTML report."""

from __future__ import annotations

import os

from qgis.core import (
    QgsProcessingException,
    QgsProcessingOutputHtml,
    QgsProcessingOutputNumber,
    QgsProcessingParameterBoolean,
    QgsProcessingParameterDefinition,
    QgsProcessingParameterEnum,
    QgsProcessingParameterFile,
    QgsProcessingParameterFolderDestination,
    QgsProcessingParameterNumber,
)

from .. import deps
from .base import CityMeshAlgorithm, ProgressBridge, methods


class CompareAlgorithm(CityMeshAlgorithm):
    """``citymesh-seg compare``: the report folder and its report.html (shown by QGIS)."""

    METHODS = "METHODS"
    TRUTH = "TRUTH"
    K_FROM_TRUTH = "K_FROM_TRUTH"
    PICTURES = "PICTURES"
    OUTPUT = "OUTPUT"
    HTML = "HTML"
    VARIANTS = "VARIANTS"
    BUILDINGS = "BUILDINGS"
    needs_layers = False

    def name(self):
        return "compare"

    def displayName(self):
        return self.tr("Compare the segmentation methods")

    def shortHelpString(self):
        return self.tr(
            "Runs every segmentation method (or those chosen), each with its paper preset and "
            "its building preset, on the same inputs with the same seed, scores every building "
            "against its own truth and writes a report folder: report.html (tables, plots and "
            "pictures on one page that works offline; QGIS shows it in the Results Viewer), "
            "report.md, report.csv (per method and preset the mean and spread of every metric, "
            "seconds per building and per 10 000 faces), buildings.csv (every building's scores), "
            "metrics.png, time.png and pictures.png.\n\n"
            "Truth: CityGML / CityJSON semantic surfaces (never shown to the methods) give the "
            "area accuracy per face and with one class per segment (the vote), IoU / F1 per "
            "class and the instance scores against the thematic surfaces; meshes with human "
            "segmentations (a folder laid out as the Princeton benchmark's, FOLDER/<file stem>/"
            "*.seg) give the benchmark's Rand Index error, Hamming distance, cut discrepancy and "
            "consistency errors. On building models the building presets give each segment one "
            "class (voted area accuracy 0.996-0.997 on the labelled test files) where the "
            "paper presets mix roofs and walls (0.54-0.67); kmeans++ with its building preset "
            "is what the segment algorithm runs by default."
        )

    def initAlgorithm(self, config=None):
        self.add_files_parameter()
        self._methods = methods()
        m = QgsProcessingParameterEnum(
            self.METHODS,
            self.tr("Methods (empty: all)"),
            options=list(self._methods),
            allowMultiple=True,
            defaultValue=None,
            optional=True,
        )
        m.setHelp(self.tr("Each chosen method runs with its paper preset and with every preset it declares."))
        self.addParameter(m)
        truth = QgsProcessingParameterFile(
            self.TRUTH,
            self.tr("Human segmentations (folder: FOLDER/<file stem>/*.seg; empty: the files' own surfaces)"),
            behavior=QgsProcessingParameterFile.Folder,
            optional=True,
        )
        truth.setHelp(
            self.tr(
                "Meshes (OFF, OBJ, ...) are scored against human segmentations laid out as the Princeton "
                "benchmark's: FOLDER/<file stem>/*.seg (Rand Index, Hamming, cut discrepancy, GCE, LCE). "
                "CityGML / CityJSON files with semantic surfaces are scored against those (accuracy, IoU, "
                "F1 per class, instance metrics) without this folder."
            )
        )
        self.addParameter(truth)
        k_truth = QgsProcessingParameterBoolean(
            self.K_FROM_TRUTH, self.tr("K from the first human segmentation (the benchmark's k given)"), False
        )
        k_truth.setHelp(
            self.tr("Methods that take K get the number of segments of each mesh's first human segmentation.")
        )
        self.addParameter(k_truth)
        pictures = QgsProcessingParameterNumber(
            self.PICTURES,
            self.tr("Buildings drawn per method"),
            QgsProcessingParameterNumber.Integer,
            defaultValue=3,
            minValue=0,
        )
        pictures.setHelp(
            self.tr("Buildings drawn side by side per method in report.html (faces by segment and class).")
        )
        jobs = self.jobs_parameter()
        seed = QgsProcessingParameterNumber(
            self.SEED, self.tr("Random seed"), QgsProcessingParameterNumber.Integer, defaultValue=0
        )
        seed.setHelp(self.tr("The same seed for every method (kmeans++ and spectral are randomized): reproducible."))
        for p in (pictures, jobs, seed, self.input_crs_parameter()):
            p.setFlags(p.flags() | QgsProcessingParameterDefinition.FlagAdvanced)
            self.addParameter(p)
        self.addParameter(QgsProcessingParameterFolderDestination(self.OUTPUT, self.tr("Report folder")))
        self.addOutput(QgsProcessingOutputHtml(self.HTML, self.tr("Methods compared")))
        self.addOutput(QgsProcessingOutputNumber(self.VARIANTS, self.tr("Methods and presets compared")))
        self.addOutput(QgsProcessingOutputNumber(self.BUILDINGS, self.tr("Buildings scored (per method)")))

    def processAlgorithm(self, parameters, context, feedback):
        return self.run_guarded(self._process, parameters, context, feedback)

    def chosen_methods(self, parameters, context):
        """The method names chosen, or None (all)."""
        picked = self.parameterAsEnums(parameters, self.METHODS, context)
        names = getattr(self, "_methods", None) or methods()
        return [names[i] for i in picked] or None

    def _process(self, parameters, context, feedback):
        files = self.input_files(parameters, context)
        self.check_dependencies(files)
        if not deps.is_available("matplotlib"):  # the plots and pictures: said before anything runs
            raise QgsProcessingException(deps.message([("matplotlib", "matplotlib")]))
        from citymesh_seg.api import Cancelled, CityMeshError, run_compare

        out = self.parameterAsString(parameters, self.OUTPUT, context)
        if not out:
            raise QgsProcessingException(self.tr("No report folder given"))
        truth = self.parameterAsFile(parameters, self.TRUTH, context) or None
        k_from_truth = self.parameterAsBool(parameters, self.K_FROM_TRUTH, context)
        if k_from_truth and truth is None:
            raise QgsProcessingException(self.tr("K from the human segmentations needs their folder (TRUTH)"))
        try:
            summaries = run_compare(
                files,
                out,
                methods=self.chosen_methods(parameters, context),
                truth_dir=truth,
                k_from_truth=k_from_truth,
                jobs=self.jobs(parameters, context),
                seed=self.parameterAsInt(parameters, self.SEED, context),
                pictures=self.parameterAsInt(parameters, self.PICTURES, context),
                progress=ProgressBridge(feedback, 0.0, 100.0),
                reader_options={
                    **self.reader_options(parameters, context),
                    **self.crs_options(parameters, context, feedback),
                },
            )
        except Cancelled:
            raise QgsProcessingException(self.tr("Canceled")) from None
        except (CityMeshError, ValueError) as exc:
            raise QgsProcessingException(str(exc)) from None
        html = os.path.join(out, "report.html")
        for label, s in summaries.items():
            if s.get("failed"):
                feedback.reportError(f"{label}: {s['failed']} building(s) or file(s) failed", False)
        n = max((s.get("buildings", 0) for s in summaries.values()), default=0)
        if not n:
            raise QgsProcessingException(self.tr("No building could be segmented") + f" (report: {html})")
        feedback.pushInfo(f"{len(summaries)} methods and presets on {n} buildings -> {html}")
        return {self.OUTPUT: out, self.HTML: html, self.VARIANTS: len(summaries), self.BUILDINGS: n}
