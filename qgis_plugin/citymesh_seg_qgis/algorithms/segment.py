"""citymesh_seg:segment -- segment building models into a styled MultiPolygonZ layer."""

from __future__ import annotations

import json
import math
import os

from qgis.core import (
    QgsCoordinateReferenceSystem,
    QgsFeature,
    QgsFeatureSink,
    QgsField,
    QgsFields,
    QgsGeometry,
    QgsProcessing,
    QgsProcessingException,
    QgsProcessingOutputNumber,
    QgsProcessingParameterBoolean,
    QgsProcessingParameterEnum,
    QgsProcessingParameterFeatureSink,
    QgsWkbTypes,
)
from qgis.PyQt.QtCore import QVariant

from ..style import ClassStylePostProcessor
from .base import CityMeshAlgorithm

#: output attributes and their QGIS types (the package's COLUMNS, checked at run time)
FIELDS = (
    ("building_id", QVariant.String),
    ("surface_id", QVariant.String),
    ("segment", QVariant.Int),
    ("class", QVariant.String),
    ("confidence", QVariant.Double),
    ("area", QVariant.Double),
    ("slope", QVariant.Double),
    ("azimuth", QVariant.Double),
    ("z_min", QVariant.Double),
    ("z_max", QVariant.Double),
    ("method", QVariant.String),
    ("type", QVariant.String),
    ("parent_id", QVariant.String),
    ("lod", QVariant.String),
    ("polygon_id", QVariant.String),
    ("roof_type", QVariant.String),
    ("roof_type_code", QVariant.Int),
)
LEVELS = ("segment", "polygon", "face")


def output_fields() -> QgsFields:
    fields = QgsFields()
    for name, typ in FIELDS:
        fields.append(QgsField(name, typ))
    return fields


def qgis_crs(crs_text) -> QgsCoordinateReferenceSystem:
    """QgsCoordinateReferenceSystem of ``"EPSG:xxxx"`` or a WKT (invalid for None)."""
    if not crs_text:
        return QgsCoordinateReferenceSystem()
    if crs_text.upper().startswith(("EPSG:", "ESRI:", "IGNF:")):
        return QgsCoordinateReferenceSystem(crs_text)
    return QgsCoordinateReferenceSystem.fromWkt(crs_text)


def _qvariant_type(column) -> QVariant.Type:
    """The QGIS field type of a frame column: integers, reals, booleans, else text."""
    kind = getattr(column.dtype, "kind", "O")
    return {"i": QVariant.LongLong, "u": QVariant.LongLong, "f": QVariant.Double, "b": QVariant.Bool}.get(
        kind, QVariant.String
    )


def _value(v):
    """A frame value as a QGIS attribute: NaN and pandas' NA -> NULL, numpy scalars ->
    Python, dicts and lists -> JSON text."""
    if v is None or type(v).__name__ in ("NAType", "NaTType"):
        return None
    if hasattr(v, "item"):
        v = v.item()
    if isinstance(v, float) and math.isnan(v):
        return None
    if isinstance(v, (dict, list, tuple)):
        return json.dumps(v, ensure_ascii=False, default=str)
    return v


class SegmentAlgorithm(CityMeshAlgorithm):
    """Segment building models and write one MultiPolygonZ feature per segment / polygon / face."""

    LEVEL = "LEVEL"
    ATTRIBUTES = "ATTRIBUTES"
    OUTPUT = "OUTPUT"
    BUILDINGS = "BUILDINGS"
    FEATURES = "FEATURES"
    FAILED = "FAILED"

    def name(self):
        return "segment"

    def displayName(self):
        return self.tr("Segment building models")

    def shortHelpString(self):
        return self.tr(
            "Segments every building of the input models (CityGML, CityJSON, Collada/KML/KMZ, "
            "OBJ/PLY/OFF/STL) into parts with the chosen method, classifies the faces as "
            "RoofSurface / WallSurface / GroundSurface / OuterCeilingSurface / ..., and writes a "
            "MultiPolygonZ layer with one feature per segment, source polygon or face: building_id, "
            "surface_id, segment, class, confidence, area (m²), slope and azimuth (degrees), "
            "z_min, z_max, method, type, parent_id, lod, polygon_id, and the building's roof type "
            "derived from its geometry (roof_type: flat, shed, gable, hip, half-hip, mansard, "
            "pyramid, mixed, other; roof_type_code: the AdV / SIG3D roofType code). "
            "The layer is in the input's CRS unless a target CRS is given, "
            "and is styled by class when loaded. A building that cannot be segmented is reported "
            "and the others go on."
        )

    def initAlgorithm(self, config=None):
        self.add_input_parameters()
        level = QgsProcessingParameterEnum(self.LEVEL, self.tr("One feature per"), options=list(LEVELS), defaultValue=0)
        level.setHelp(
            self.tr(
                "segment (default): one feature per segment and class; polygon: per source polygon piece "
                "and class (the input's polygons, cut where segments meet); face: per triangle. The class "
                "of each face comes from Class per (advanced): per face, or voted per segment; the layer's "
                "area per class is the classification's at every level."
            )
        )
        self.addParameter(level)
        self.add_crs_parameter()
        attrs = QgsProcessingParameterBoolean(self.ATTRIBUTES, self.tr("Add the input's attributes as columns"), False)
        attrs.setHelp(
            self.tr(
                "CityGML / CityJSON attributes (function, roofType, measuredHeight, generic attributes, "
                "address, ...) as typed columns after the package's, a BuildingPart inheriting its "
                "Building's (citymesh-seg --attributes)."
            )
        )
        self.addParameter(attrs)
        self.add_advanced_parameters()
        self.addParameter(
            QgsProcessingParameterFeatureSink(self.OUTPUT, self.tr("Segments"), QgsProcessing.TypeVectorPolygon)
        )
        self.addOutput(QgsProcessingOutputNumber(self.BUILDINGS, self.tr("Buildings segmented")))
        self.addOutput(QgsProcessingOutputNumber(self.FEATURES, self.tr("Features written")))
        self.addOutput(QgsProcessingOutputNumber(self.FAILED, self.tr("Files or buildings that failed")))

    def processAlgorithm(self, parameters, context, feedback):
        return self.run_guarded(self._process, parameters, context, feedback)

    def _process(self, parameters, context, feedback):
        files = self.input_files(parameters, context)
        self.check_dependencies(files)
        from citymesh_seg.api import COLUMNS, CityMeshError, crs_string, output_crs, to_layer

        missing_cols = [c for c in COLUMNS if c not in dict(FIELDS)]
        if missing_cols:  # the package grew an attribute the plugin does not know yet
            feedback.pushWarning(f"attributes not written: {', '.join(missing_cols)}")
        level = LEVELS[self.parameterAsEnum(parameters, self.LEVEL, context)]
        to_crs = self.target_crs(parameters, context)

        results, failures = self.segment(files, parameters, context, feedback, 0.0, 90.0)
        if feedback.isCanceled():
            raise QgsProcessingException(self.tr("Canceled: nothing was written"))
        feedback.setProgressText(f"building the {level} layer")
        try:
            out_crs = output_crs(results, to_crs)
            crs_text = crs_string(out_crs)
            gdf = to_layer(results, level=level, to_crs=to_crs, attributes=self._attributes(parameters, context))
        except (CityMeshError, ValueError) as exc:
            raise QgsProcessingException(str(exc)) from None
        if feedback.isCanceled():
            raise QgsProcessingException(self.tr("Canceled: nothing was written"))

        # only now, with everything computed, is the output created
        fields = output_fields()
        extra = [c for c in gdf.columns if c not in dict(FIELDS) and c != "geometry"]
        for c in extra:  # the input's own attributes (ATTRIBUTES), typed as the package typed them
            fields.append(QgsField(c, _qvariant_type(gdf[c])))
        sink, dest_id = self.parameterAsSink(
            parameters, self.OUTPUT, context, fields, QgsWkbTypes.MultiPolygonZ, qgis_crs(crs_text)
        )
        if sink is None:
            raise QgsProcessingException(self.invalidSinkError(parameters, self.OUTPUT))
        wkbs = gdf.geometry.to_wkb(output_dimension=3)
        names = [n for n, _ in FIELDS] + extra
        cols = [gdf[n].tolist() for n in names]
        n = len(gdf)
        for i in range(n + 1):
            if feedback.isCanceled():  # also after the last feature: no output on cancel
                del sink
                self._remove_output(parameters, context)
                raise QgsProcessingException(self.tr("Canceled: nothing was written"))
            if i == n:
                break
            if i % 100 == 0:
                feedback.setProgress(90.0 + 10.0 * i / max(n, 1))
            f = QgsFeature(fields)
            geom = QgsGeometry()
            geom.fromWkb(bytes(wkbs.iloc[i]))
            if QgsWkbTypes.flatType(geom.wkbType()) == QgsWkbTypes.Polygon:
                geom.convertToMultiType()
            f.setGeometry(geom)
            f.setAttributes([_value(c[i]) for c in cols])
            if not sink.addFeature(f, QgsFeatureSink.FastInsert):
                raise QgsProcessingException(self.writeFeatureError(sink, parameters, self.OUTPUT))
        del sink  # the file is complete
        self._same_crs_as_the_package(dest_id, out_crs, feedback)
        feedback.setProgress(100.0)
        feedback.pushInfo(f"{len(results)} buildings, {n} features ({level}) -> {dest_id}")

        if context.willLoadLayerOnCompletion(dest_id):
            details = context.layerToLoadOnCompletionDetails(dest_id)
            details.setPostProcessor(ClassStylePostProcessor.create())
        return {self.OUTPUT: dest_id, self.BUILDINGS: len(results), self.FEATURES: n, self.FAILED: len(failures)}

    def _same_crs_as_the_package(self, dest_id, crs, feedback):
        """A GeoPackage output gets the CRS the package's writer gives it: QGIS 3.22's
        writer keeps only the horizontal part of a compound CRS (PLATEAU's EPSG:6697
        became EPSG:6668, where ``citymesh-seg segment`` writes EPSG:6697)."""
        path, _, opts = str(dest_id).partition("|")
        if crs is None or not (path.lower().endswith(".gpkg") and os.path.isfile(path)):
            return
        from citymesh_seg.api import CityMeshError, set_gpkg_crs

        layer = opts.split("layername=", 1)[1].split("|")[0] if "layername=" in opts else None
        try:
            if set_gpkg_crs(path, crs, layer):
                feedback.pushDebugInfo(f"{path}: layer CRS set to {crs.name}, as citymesh-seg writes it")
        except CityMeshError as exc:  # the layer stays as QGIS wrote it
            feedback.pushWarning(f"{path}: could not set the layer CRS to {crs.name}: {exc}")

    def _attributes(self, parameters, context) -> bool:
        return parameters.get(self.ATTRIBUTES) is not None and self.parameterAsBoolean(
            parameters, self.ATTRIBUTES, context
        )

    def _remove_output(self, parameters, context):
        """Delete a file output written so far (cancel while writing)."""
        out = self.parameterAsOutputLayer(parameters, self.OUTPUT, context)
        path = out.split("|")[0] if out else ""
        if path and os.path.isfile(path):
            for p in (path, path + "-wal", path + "-shm", path + "-journal"):
                try:
                    os.remove(p)
                except OSError:
                    pass
