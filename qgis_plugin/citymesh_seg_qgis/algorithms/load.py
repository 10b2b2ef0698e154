"""citymesh_seg:load -- a city model as it is: its semantic surfaces as styled layers."""

from __future__ import annotations

import os

from qgis.core import (
    QgsProcessingContext,
    QgsProcessingException,
    QgsProcessingOutputMultipleLayers,
    QgsProcessingOutputNumber,
    QgsProcessingParameterBoolean,
    QgsProcessingParameterEnum,
    QgsProcessingParameterExtent,
    QgsProcessingParameterFileDestination,
    QgsProcessingParameterString,
)

from ..style import ClassStylePostProcessor
from .base import CityMeshAlgorithm, ProgressBridge

#: the TYPES enum: object types that can be loaded (new ones are appended)
TYPES = ("Building", "BuildingPart")


class LoadAlgorithm(CityMeshAlgorithm):
    """Read building models into GeoPackage layers without segmenting them."""

    TYPES = "TYPES"
    SPLIT = "SPLIT"
    EXTENT = "EXTENT"
    OUTPUT = "OUTPUT"
    LAYERS = "LAYERS"
    BUILDINGS = "BUILDINGS"
    OUTSIDE = "OUTSIDE"
    FAILED = "FAILED"
    needs_layers = True

    def name(self):
        return "load"

    def displayName(self):
        return self.tr("Load a city model (semantic surfaces, no segmentation)")

    def shortHelpString(self):
        return self.tr(
            "Reads CityGML 1-3, CityJSON / CityJSONSeq, Collada / KML / KMZ, OBJ / PLY / OFF / STL and "
            "GeoPackages of surfaces into MultiPolygonZ layers as they are, without segmenting: "
            "one feature per thematic surface with its class (RoofSurface, WallSurface, "
            "GroundSurface, ...), surface and "
            "building ids, type, parent_id, lod and the building's own attributes as columns. Where "
            "the file gives a face no class (Collada, a MultiSurface without semantics), the class "
            "is derived from the geometry and the method column says 'derived (classify)' (file: "
            "the file's own). The layers are styled by class in 2D and 3D, like the segment "
            "output. A point cloud (LAS / LAZ, PLY, PCD, XYZ) has no surfaces to read: its points "
            "go to a PointZ layer 'points' with the class of each derived from the geometry.\n\n"
            "LoD: the one to read (empty: the highest). Object types: which ones to keep. One "
            "layer per type and LoD: Building_lod2, BuildingPart_lod2, ... instead of one "
            "'surfaces' layer. Extent (any CRS): only buildings whose bounds meet it are kept, "
            "while reading, so that a file larger than memory can be browsed by area. CRS of the "
            "inputs: every file read in it; empty: each file's own, and the project's CRS for "
            "files without one, with a warning in the log."
        )

    def initAlgorithm(self, config=None):
        self.add_files_parameter()
        lod = QgsProcessingParameterString(
            self.LOD, self.tr("LoD to read (e.g. 2, or 2.2 for CityJSON; empty: the highest)"), optional=True
        )
        lod.setHelp(self.tr("The LoD whose geometry is read; empty: each building's highest."))
        self.addParameter(lod)
        types = QgsProcessingParameterEnum(
            self.TYPES, self.tr("Object types"), options=list(TYPES), allowMultiple=True, defaultValue=[0, 1]
        )
        types.setHelp(self.tr("Buildings, building parts, or both (a Collada model is a Building)."))
        self.addParameter(types)
        split = QgsProcessingParameterBoolean(self.SPLIT, self.tr("One layer per object type and LoD"), False)
        split.setHelp(self.tr("Building_lod2, BuildingPart_lod2, ... (a Collada model: Building_lodx)."))
        self.addParameter(split)
        extent = QgsProcessingParameterExtent(self.EXTENT, self.tr("Only buildings within"), optional=True)
        extent.setHelp(self.tr("Buildings whose bounds meet this extent (in its own CRS) are kept; empty: all."))
        self.addParameter(extent)
        in_crs = self.input_crs_parameter()
        self.addParameter(in_crs)
        self.addParameter(
            QgsProcessingParameterFileDestination(self.OUTPUT, self.tr("GeoPackage"), "GeoPackage (*.gpkg)")
        )
        self.addOutput(QgsProcessingOutputMultipleLayers(self.LAYERS, self.tr("Layers")))
        self.addOutput(QgsProcessingOutputNumber(self.BUILDINGS, self.tr("Buildings loaded")))
        self.addOutput(QgsProcessingOutputNumber(self.OUTSIDE, self.tr("Buildings outside the extent or types")))
        self.addOutput(QgsProcessingOutputNumber(self.FAILED, self.tr("Files that failed")))

    def processAlgorithm(self, parameters, context, feedback):
        return self.run_guarded(self._process, parameters, context, feedback)

    def _bbox(self, parameters, context):
        """(x0, y0, x1, y1) and its CRS string, or (None, None)."""
        if parameters.get(self.EXTENT) in (None, ""):
            return None, None
        crs = self.parameterAsExtentCrs(parameters, self.EXTENT, context)
        rect = self.parameterAsExtent(parameters, self.EXTENT, context, crs)
        if rect.isNull() or rect.isEmpty():
            return None, None
        crs_text = (crs.authid() or crs.toWkt()) if crs.isValid() else None
        return (rect.xMinimum(), rect.yMinimum(), rect.xMaximum(), rect.yMaximum()), crs_text

    def _crs(self, parameters, context, feedback) -> dict:
        """INPUT_CRS for every file (as ``--crs``), else the project's for files without one."""
        opts = self.crs_options(parameters, context, feedback)
        if opts.get("default_crs"):
            feedback.pushInfo(f"files without a CRS are read in the project's CRS, {opts['default_crs']}")
            return {"fallback_crs": opts["default_crs"]}
        return opts

    def _process(self, parameters, context, feedback):
        files = self.input_files(parameters, context)
        self.check_dependencies(files)
        from citymesh_seg.api import Cancelled, CityMeshError, load_layers, write_layers

        out = self.parameterAsFileOutput(parameters, self.OUTPUT, context)
        if not out.lower().endswith(".gpkg"):
            raise QgsProcessingException(f"{out}: the output must be a GeoPackage (.gpkg)")
        if os.path.abspath(out) in {os.path.abspath(f) for f in files}:
            raise QgsProcessingException(f"{out}: is also an input; refusing to overwrite it")
        chosen = self.parameterAsEnums(parameters, self.TYPES, context)
        types = [TYPES[i] for i in chosen] or list(TYPES)
        bbox, bbox_crs = self._bbox(parameters, context)
        try:
            layers, rep = load_layers(
                files,
                split=self.parameterAsBoolean(parameters, self.SPLIT, context),
                lod=self.lod(parameters, context),
                types=types,
                bbox=bbox,
                bbox_crs=bbox_crs,
                **self._crs(parameters, context, feedback),
                progress=ProgressBridge(feedback, 0.0, 90.0),
            )
        except Cancelled:
            raise QgsProcessingException(self.tr("Canceled: nothing was written")) from None
        except (CityMeshError, ValueError) as exc:
            raise QgsProcessingException(str(exc)) from None
        for what, why in rep["failures"]:
            feedback.reportError(f"failed: {what}: {why}", False)
        if feedback.isCanceled():
            raise QgsProcessingException(self.tr("Canceled: nothing was written"))
        try:
            names = write_layers(layers, out)
        except (CityMeshError, ValueError, OSError) as exc:
            raise QgsProcessingException(str(exc)) from None
        uris = [f"{out}|layername={n}" for n in names]
        for uri, n in zip(uris, names):
            details = QgsProcessingContext.LayerDetails(n, context.project(), self.OUTPUT)
            details.setPostProcessor(ClassStylePostProcessor.create())
            context.addLayerToLoadOnCompletion(uri, details)
        feedback.setProgress(100.0)
        feedback.pushInfo(
            f"{rep['buildings']} buildings in {len(names)} layer(s) ({', '.join(names)}), "
            f"{rep['outside']} outside the extent or types -> {out}"
        )
        return {
            self.OUTPUT: out,
            self.LAYERS: uris,
            self.BUILDINGS: rep["buildings"],
            self.OUTSIDE: rep["outside"],
            self.FAILED: len(rep["failures"]),
        }
