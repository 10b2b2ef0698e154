"""citymesh_seg:export -- building models to CityGML 2.0 / CityJSON 2.0 with semantic surfaces."""

from __future__ import annotations

import os

from qgis.core import (
    QgsProcessingException,
    QgsProcessingOutputNumber,
    QgsProcessingParameterEnum,
    QgsProcessingParameterFileDestination,
)

from .base import CityMeshAlgorithm

#: file filter of the output; the first is the default
OUTPUT_FILTER = "CityGML 2.0 (*.gml);;CityJSON 2.0 (*.city.json *.json)"
OUTPUT_SUFFIXES = (".gml", ".citygml", ".city.json", ".json")


class ExportAlgorithm(CityMeshAlgorithm):
    """Segment and classify building models, write them with semantic surfaces."""

    CLASSES = "CLASSES"
    CLASS_OPTIONS = ("segment and classify (method above)", "keep the input's semantic surfaces")
    OUTPUT = "OUTPUT"
    BUILDINGS = "BUILDINGS"
    FAILED = "FAILED"
    needs_layers = False

    def name(self):
        return "export"

    def displayName(self):
        return self.tr("Export CityGML / CityJSON with semantic surfaces")

    def shortHelpString(self):
        return self.tr(
            "Writes the buildings of the input models as CityGML 2.0 (.gml) or CityJSON 2.0 "
            "(.city.json) with RoofSurface / WallSurface / GroundSurface / ... boundary surfaces. "
            "By default the buildings are segmented and classified with the chosen method, which "
            "gives semantic surfaces to models that have none (Collada, OBJ, ...); or the input's "
            "own semantic surfaces are kept (a format conversion). The output is in the input's "
            "CRS unless a target CRS is given. Nothing is written when the run is canceled."
        )

    def initAlgorithm(self, config=None):
        self.add_input_parameters()
        self.addParameter(
            QgsProcessingParameterEnum(
                self.CLASSES, self.tr("Semantic surfaces"), options=list(self.CLASS_OPTIONS), defaultValue=0
            )
        )
        self.add_crs_parameter()
        self.add_advanced_parameters()
        self.addParameter(QgsProcessingParameterFileDestination(self.OUTPUT, self.tr("City model file"), OUTPUT_FILTER))
        self.addOutput(QgsProcessingOutputNumber(self.BUILDINGS, self.tr("Buildings written")))
        self.addOutput(QgsProcessingOutputNumber(self.FAILED, self.tr("Files or buildings that failed")))

    def processAlgorithm(self, parameters, context, feedback):
        return self.run_guarded(self._process, parameters, context, feedback)

    def _process(self, parameters, context, feedback):
        files = self.input_files(parameters, context)
        self.check_dependencies(files)
        from citymesh_seg.api import Cancelled, CityMeshError, read_files, save

        out = self.parameterAsFileOutput(parameters, self.OUTPUT, context)
        if not out:
            raise QgsProcessingException(self.tr("No output file given"))
        if not out.lower().endswith(OUTPUT_SUFFIXES):
            raise QgsProcessingException(f"{out}: the output must be CityGML (.gml) or CityJSON (.city.json)")
        if os.path.abspath(out) in {os.path.abspath(f) for f in files}:
            raise QgsProcessingException(f"{out}: is also an input; refusing to overwrite it")
        keep = self.parameterAsEnum(parameters, self.CLASSES, context) == 1
        if keep:
            from .base import ProgressBridge

            try:
                items, failures = read_files(
                    files, lod=self.lod(parameters, context), progress=ProgressBridge(feedback, 0.0, 90.0)
                )
            except Cancelled:
                raise QgsProcessingException(self.tr("Canceled: nothing was written")) from None
            except CityMeshError as exc:
                raise QgsProcessingException(str(exc)) from None
            for _what, why in failures:
                feedback.reportError(f"failed: {why}", False)
            if not items:
                raise QgsProcessingException(self.tr("No building could be read"))
        else:
            items, failures = self.segment(files, parameters, context, feedback, 0.0, 90.0)
        if feedback.isCanceled():
            raise QgsProcessingException(self.tr("Canceled: nothing was written"))
        feedback.setProgressText(f"writing {out}")
        opts = {}
        to_crs = self.target_crs(parameters, context)
        if to_crs:
            opts["to_crs"] = to_crs
        try:
            save(items, out, **opts)  # written to a temporary name, then renamed
        except (CityMeshError, ValueError) as exc:
            raise QgsProcessingException(str(exc)) from None
        feedback.setProgress(100.0)
        feedback.pushInfo(f"{len(items)} buildings -> {out}")
        return {self.OUTPUT: out, self.BUILDINGS: len(items), self.FAILED: len(failures)}
