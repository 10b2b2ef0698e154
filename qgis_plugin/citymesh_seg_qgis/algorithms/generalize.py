"""citymesh_seg:generalize -- LoD1 / LoD0 / facet / simplified models of buildings, as CityGML / CityJSON."""

from __future__ import annotations

import os

from qgis.core import (
    QgsProcessingException,
    QgsProcessingOutputNumber,
    QgsProcessingParameterDefinition,
    QgsProcessingParameterEnum,
    QgsProcessingParameterFileDestination,
    QgsProcessingParameterNumber,
    QgsProcessingParameterString,
)

from .base import CityMeshAlgorithm, ProgressBridge

#: file filter of the output; the first is the default
OUTPUT_FILTER = "CityGML (*.gml);;CityJSON 2.0 (*.city.json *.json)"
OUTPUT_SUFFIXES = (".gml", ".citygml", ".city.json", ".json")
#: the TO enum (``citymesh-seg generalize --to``), in this order; new targets are appended
#: (a saved model stores the index)
TARGETS = ("lod1", "lod0", "facets", "simplified")
#: used for ANGLE / MIN_AREA when citymesh_seg cannot be imported (the algorithm then
#: refuses to run and says what is missing); a test pins them to the package's
FALLBACK_DEFAULTS = {"angle": 10.0, "min_area": 1.0}


def generalize_defaults() -> dict:
    """The package's default tolerances of ``generalize`` (``api.GENERALIZE_DEFAULTS``)."""
    try:
        from citymesh_seg.api import GENERALIZE_DEFAULTS
    except ImportError:
        return FALLBACK_DEFAULTS
    return GENERALIZE_DEFAULTS


class GeneralizeAlgorithm(CityMeshAlgorithm):
    """``citymesh-seg generalize``: derived models of the input buildings."""

    TO = "TO"
    HEIGHT = "HEIGHT"
    ANGLE = "ANGLE"
    MIN_AREA = "MIN_AREA"
    OUTPUT = "OUTPUT"
    BUILDINGS = "BUILDINGS"
    FAILED = "FAILED"
    needs_layers = False

    def name(self):
        return "generalize"

    def displayName(self):
        return self.tr("Generalize: LoD1 / LoD0 / facets / simplified")

    def shortHelpString(self):
        return self.tr(
            "Derives a simpler model of every building, written as CityGML or CityJSON.\n\n"
            "lod1: the LoD1 block, the footprint (the union of the ground surfaces, or of the "
            "projection of all faces when there are none) extruded from the ground to a roof "
            "height; a closed Solid with Roof / Wall / Ground surfaces (CityGML 3.0, since 2.0 "
            "has no thematic surfaces below LoD 2). The blocks carry measuredHeight and "
            "lod1HeightRule.\n\n"
            "lod0: the footprint at the ground and the roof edge (the outline of the roof "
            "surfaces) at the eaves (CityGML 2.0 lod0FootPrint and lod0RoofEdge).\n\n"
            "facets: a planar polygon per facet of one class (coplanar polygons or triangles "
            "merged, holes kept); a Solid where the shell is closed. Made from the file's own "
            "classes when every face has one, else from the default segmentation.\n\n"
            "simplified: the facets with near-coplanar neighbours of one class merged (within "
            "Angle) and facets smaller than Minimum area given to a neighbour; points move onto "
            "the merged planes, by at most 5 cm.\n\n"
            "Roof height (lod1): max, median, min, or roof_pNN, the area-weighted NNth percentile "
            "of the heights of the roof surfaces (default roof_p70, as the 3D BAG's LoD1.2). The "
            "input's attributes are kept; facets and simplified models carry the derived roof "
            "type (roofType, or derivedRoofType beside the input's own)."
        )

    def initAlgorithm(self, config=None):
        defaults = generalize_defaults()
        self.add_files_parameter()
        to = QgsProcessingParameterEnum(self.TO, self.tr("Derive"), options=list(TARGETS), defaultValue=0)
        to.setHelp(
            self.tr(
                "lod1: closed blocks; lod0: footprint and roof edge; facets: a planar polygon per facet of "
                "one class; simplified: facets with near-coplanar neighbours merged and small ones dropped."
            )
        )
        self.addParameter(to)
        height = QgsProcessingParameterString(self.HEIGHT, self.tr("Roof height rule"), defaultValue="roof_p70")
        height.setHelp(self.tr("max, median, min or roof_pNN (the area-weighted NNth percentile of the roof heights)"))
        self.addParameter(height)
        angle = QgsProcessingParameterNumber(
            self.ANGLE,
            self.tr("Angle between facets merged (simplified), degrees"),
            QgsProcessingParameterNumber.Double,
            defaultValue=defaults["angle"],
            minValue=0.0,
            maxValue=89.9,
        )
        area = QgsProcessingParameterNumber(
            self.MIN_AREA,
            self.tr("Minimum facet area (simplified), m²"),
            QgsProcessingParameterNumber.Double,
            defaultValue=defaults["min_area"],
            minValue=0.0,
        )
        angle.setHelp(self.tr("simplified: adjacent facets of one class whose normals are this close are merged."))
        area.setHelp(self.tr("simplified: facets smaller than this join the neighbour they share most edge with."))
        for p in (angle, area, self.input_crs_parameter()):
            p.setFlags(p.flags() | QgsProcessingParameterDefinition.FlagAdvanced)
            self.addParameter(p)
        self.addParameter(QgsProcessingParameterFileDestination(self.OUTPUT, self.tr("City model file"), OUTPUT_FILTER))
        self.addOutput(QgsProcessingOutputNumber(self.BUILDINGS, self.tr("Models written")))
        self.addOutput(QgsProcessingOutputNumber(self.FAILED, self.tr("Files or buildings that failed")))

    def processAlgorithm(self, parameters, context, feedback):
        return self.run_guarded(self._process, parameters, context, feedback)

    def _process(self, parameters, context, feedback):
        files = self.input_files(parameters, context)
        self.check_dependencies(files)
        from citymesh_seg.api import Cancelled, CityMeshError, generalized, save

        out = self.parameterAsFileOutput(parameters, self.OUTPUT, context)
        if not out or not out.lower().endswith(OUTPUT_SUFFIXES):
            raise QgsProcessingException(f"{out}: the output must be CityGML (.gml) or CityJSON (.city.json)")
        if os.path.abspath(out) in {os.path.abspath(f) for f in files}:
            raise QgsProcessingException(f"{out}: is also an input; refusing to overwrite it")
        height = (self.parameterAsString(parameters, self.HEIGHT, context) or "roof_p70").strip()
        to = TARGETS[self.parameterAsEnum(parameters, self.TO, context)]
        angle = self.parameterAsDouble(parameters, self.ANGLE, context)
        min_area = self.parameterAsDouble(parameters, self.MIN_AREA, context)
        try:
            blocks, failures = generalized(
                files,
                to,
                height=height,
                angle=angle,
                min_area=min_area,
                progress=ProgressBridge(feedback, 0.0, 90.0),
                **self.crs_options(parameters, context, feedback),
            )
        except Cancelled:
            raise QgsProcessingException(self.tr("Canceled: nothing was written")) from None
        except (CityMeshError, ValueError) as exc:
            raise QgsProcessingException(str(exc)) from None
        for what, why in failures:
            feedback.reportError(f"failed: {what}: {why}", False)
        if not blocks:
            raise QgsProcessingException(self.tr("No model could be made"))
        try:
            save(blocks, out)  # written to a temporary name, then renamed
        except (CityMeshError, ValueError) as exc:
            raise QgsProcessingException(str(exc)) from None
        feedback.setProgress(100.0)
        what = f"LoD1 blocks ({height})" if to == "lod1" else f"{to} models"
        feedback.pushInfo(f"{len(blocks)} {what} -> {out}")
        return {self.OUTPUT: out, self.BUILDINGS: len(blocks), self.FAILED: len(failures)}
