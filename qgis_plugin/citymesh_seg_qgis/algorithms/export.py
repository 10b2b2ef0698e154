"""citymesh_seg:export -- building models to CityGML 2.0 / CityJSON 2.0 with semantic surfaces."""

from __future__ import annotations

import os

from qgis.core import (
    QgsProcessing,
    QgsProcessingException,
    QgsProcessingOutputNumber,
    QgsProcessingParameterEnum,
    QgsProcessingParameterFileDestination,
    QgsProcessingParameterVectorLayer,
    QgsWkbTypes,
)

from .. import deps
from .base import CityMeshAlgorithm

#: file filter of the output; the first is the default
OUTPUT_FILTER = "CityGML 2.0 (*.gml);;CityJSON 2.0 (*.city.json *.json)"
OUTPUT_SUFFIXES = (".gml", ".citygml", ".city.json", ".json")


class ExportAlgorithm(CityMeshAlgorithm):
    """Segment and classify building models, write them with semantic surfaces."""

    CLASSES = "CLASSES"
    LAYER = "LAYER"
    VERSION = "VERSION"
    VERSIONS = ("2.0", "3.0")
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
            "CRS unless a target CRS is given. Nothing is written when the run is canceled.\n\n"
            "Or from a layer: any MultiPolygonZ layer with a 'class' column (a segment or load "
            "output, edited or not, or your own): the features of one building_id are one "
            "building (each feature its own without that column), its polygons the features' "
            "polygons with their class and surface_id; type, parent_id and lod are kept, and "
            "every other column (but the computed area, slope, ...) is written as an attribute. "
            "Edit a class in QGIS, export, and the CityGML / CityJSON has the edit."
        )

    def initAlgorithm(self, config=None):
        self.add_input_parameters(optional_files=True)
        layer = QgsProcessingParameterVectorLayer(
            self.LAYER,
            self.tr("Or a layer with a 'class' column (instead of files)"),
            [QgsProcessing.TypeVectorPolygon],
            optional=True,
        )
        layer.setHelp(self.tr("A MultiPolygonZ layer with class (and building_id, surface_id) columns."))
        self.addParameter(layer)
        classes = QgsProcessingParameterEnum(
            self.CLASSES, self.tr("Semantic surfaces"), options=list(self.CLASS_OPTIONS), defaultValue=0
        )
        classes.setHelp(
            self.tr(
                "segment and classify: RoofSurface / WallSurface / ... from the geometry, with the method "
                "above (models without semantics get them); keep: the input's own surfaces, a conversion."
            )
        )
        self.addParameter(classes)
        self.add_crs_parameter()
        version = QgsProcessingParameterEnum(
            self.VERSION, self.tr("CityGML version"), options=list(self.VERSIONS), defaultValue=0
        )
        version.setHelp(
            self.tr(
                "CityGML output only: 2.0 (default) or 3.0 (citymesh-seg --citygml-version). 2.0 has no "
                "thematic surfaces below LoD 2: LoD 0/1 buildings lose their classes there (warned)."
            )
        )
        self.addParameter(version)
        self.add_advanced_parameters()
        self.addParameter(QgsProcessingParameterFileDestination(self.OUTPUT, self.tr("City model file"), OUTPUT_FILTER))
        self.addOutput(QgsProcessingOutputNumber(self.BUILDINGS, self.tr("Buildings written")))
        self.addOutput(QgsProcessingOutputNumber(self.FAILED, self.tr("Files or buildings that failed")))

    def processAlgorithm(self, parameters, context, feedback):
        return self.run_guarded(self._process, parameters, context, feedback)

    def _layer_meshes(self, source, feedback):
        """The buildings of a feature source (``api.meshes_from_features``)."""
        from citymesh_seg.api import meshes_from_features

        names = source.fields().names()
        wkbs, cols = [], {n: [] for n in names}
        for f in source.getFeatures():
            g = f.geometry()
            if g.isEmpty():
                continue
            if not QgsWkbTypes.hasZ(g.wkbType()):
                raise QgsProcessingException(f"feature {f.id()}: no Z; a city model needs 3D polygons (MultiPolygonZ)")
            wkbs.append(bytes(g.asWkb()))
            for n, v in zip(names, f.attributes()):
                cols[n].append(None if v is None or (hasattr(v, "isNull") and v.isNull()) else v)
        crs = source.crs()
        try:
            meshes = meshes_from_features(wkbs, cols, (crs.authid() or crs.toWkt()) if crs.isValid() else None)
        except ValueError as exc:
            raise QgsProcessingException(str(exc)) from None
        feedback.pushInfo(f"{len(meshes)} buildings from {len(wkbs)} features of the layer")
        return meshes

    def _process(self, parameters, context, feedback):
        # the layer itself, not a feature source: Processing's validity check would refuse
        # every wall (vertical polygons are invalid in plan)
        source = self.parameterAsVectorLayer(parameters, self.LAYER, context) if parameters.get(self.LAYER) else None
        files = [] if source is not None else self.input_files(parameters, context)
        msg = deps.check(files, layers=source is not None)  # a layer needs geopandas
        if msg:
            raise QgsProcessingException(msg)
        from citymesh_seg.api import Cancelled, CityMeshError, read_files, save

        out = self.parameterAsFileOutput(parameters, self.OUTPUT, context)
        if not out:
            raise QgsProcessingException(self.tr("No output file given"))
        if not out.lower().endswith(OUTPUT_SUFFIXES):
            raise QgsProcessingException(f"{out}: the output must be CityGML (.gml) or CityJSON (.city.json)")
        if os.path.abspath(out) in {os.path.abspath(f) for f in files}:
            raise QgsProcessingException(f"{out}: is also an input; refusing to overwrite it")
        keep = self.parameterAsEnum(parameters, self.CLASSES, context) == 1
        if source is not None:
            items, failures = self._layer_meshes(source, feedback), []
            if not items:
                raise QgsProcessingException(self.tr("The layer has no feature to export"))
        elif keep:
            from .base import ProgressBridge

            try:
                items, failures = read_files(
                    files,
                    lod=self.lod(parameters, context),
                    progress=ProgressBridge(feedback, 0.0, 90.0),
                    **self.reader_options(parameters, context),
                    **self.crs_options(parameters, context, feedback),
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
        if out.lower().endswith((".gml", ".citygml")) and parameters.get(self.VERSION) is not None:
            opts["version"] = self.VERSIONS[self.parameterAsEnum(parameters, self.VERSION, context)]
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
