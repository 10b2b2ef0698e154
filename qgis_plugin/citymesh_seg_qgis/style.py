"""The class style of segment layers: 2D categorized renderer, 3D rule-based renderer.

Colours come from ``citymesh_seg.api.CLASS_COLORS`` / ``OTHER_COLOR`` (the
package's class table, ``citymesh_seg/classes.py``, for the classes a
segmentation gives, as the PNG rendering uses them): roofs red, walls light
grey, ground dark grey, outer ceilings orange, other classes their own colour,
anything else ``OTHER_COLOR``.

2D (footprint view): walls are vertical and nearly vanish seen from above, so
features are drawn in order of ``z_max`` (lowest first): roofs end up on top of
walls and ground, as seen from above.

3D: one rule per class, polygons at their absolute heights (the layer is
MultiPolygonZ in real heights), both sides lit. Only where QGIS has its 3D
module (``qgis._3d``); elsewhere the 2D style alone is applied.
"""

from __future__ import annotations

from qgis.core import (
    QgsCategorizedSymbolRenderer,
    QgsFeatureRequest,
    QgsFillSymbol,
    QgsProcessingLayerPostProcessorInterface,
    QgsRendererCategory,
    QgsVectorLayer,
    QgsWkbTypes,
)
from qgis.PyQt.QtGui import QColor

CLASS_FIELD = "class"


def class_colors() -> tuple[dict, str]:
    """(class -> '#rrggbb', colour of other values), from the package."""
    from citymesh_seg.api import CLASS_COLORS, OTHER_COLOR

    return dict(CLASS_COLORS), OTHER_COLOR


def _label(name: str) -> str:
    return name[: -len("Surface")] if name.endswith("Surface") else name


def _fill(color: str) -> QgsFillSymbol:
    outline = QColor(color).darker(160).name()
    return QgsFillSymbol.createSimple(
        {"color": color, "outline_color": outline, "outline_width": "0.1", "outline_width_unit": "MM"}
    )


def class_renderer() -> QgsCategorizedSymbolRenderer:
    """Categorized renderer on ``class``, one category per known class plus 'other'."""
    colors, other = class_colors()
    cats = [QgsRendererCategory(name, _fill(col), _label(name)) for name, col in colors.items()]
    cats.append(QgsRendererCategory(None, _fill(other), "other"))  # all other values
    renderer = QgsCategorizedSymbolRenderer(CLASS_FIELD, cats)
    renderer.setOrderBy(QgsFeatureRequest.OrderBy([QgsFeatureRequest.OrderByClause("z_max", True)]))
    renderer.setOrderByEnabled(True)
    return renderer


def has_3d() -> bool:
    try:
        import qgis._3d  # noqa: F401
    except ImportError:
        return False
    return True


def class_renderer_3d():
    """Rule-based 3D renderer by class, or None without the 3D module."""
    try:
        from qgis._3d import Qgs3DTypes, QgsPhongMaterialSettings, QgsPolygon3DSymbol, QgsRuleBased3DRenderer
    except ImportError:
        return None
    colors, other = class_colors()

    def symbol(color):
        sym = QgsPolygon3DSymbol()
        mat = QgsPhongMaterialSettings()
        mat.setDiffuse(QColor(color))
        mat.setAmbient(QColor(color).darker(250))
        mat.setSpecular(QColor(40, 40, 40))
        sym.setMaterial(mat)
        sym.setAltitudeClamping(Qgs3DTypes.AltClampAbsolute)
        sym.setExtrusionHeight(0.0)
        sym.setCullingMode(Qgs3DTypes.NoCulling)
        sym.setAddBackFaces(True)
        return sym

    root = QgsRuleBased3DRenderer.Rule(None)
    for name, col in colors.items():
        root.appendChild(QgsRuleBased3DRenderer.Rule(symbol(col), f"\"{CLASS_FIELD}\" = '{name}'", _label(name)))
    root.appendChild(QgsRuleBased3DRenderer.Rule(symbol(other), "", "other", True))
    return QgsRuleBased3DRenderer(root)


def apply_class_style(layer: QgsVectorLayer) -> QgsVectorLayer:
    """Set the 2D (and, with the 3D module, the 3D) class renderer on ``layer``."""
    layer.setRenderer(class_renderer())
    r3d = class_renderer_3d()
    if r3d is not None:
        layer.setRenderer3D(r3d)
    layer.triggerRepaint()
    return layer


class ClassStylePostProcessor(QgsProcessingLayerPostProcessorInterface):
    """Applies the class style to an output layer when Processing loads it.

    Processing calls it on the main thread after the algorithm ran; the instance
    must outlive the algorithm run, hence :meth:`create` keeps a reference.
    """

    _instances: list = []

    def postProcessLayer(self, layer, context, feedback):
        if (
            isinstance(layer, QgsVectorLayer)
            and layer.fields().indexOf(CLASS_FIELD) >= 0
            and layer.geometryType() == QgsWkbTypes.PolygonGeometry  # a load's point layer keeps its style
        ):
            apply_class_style(layer)

    @classmethod
    def create(cls) -> ClassStylePostProcessor:
        inst = cls()
        cls._instances.append(inst)
        del cls._instances[:-16]  # a few recent runs are enough
        return inst
