"""Pictures of segmentations: faces coloured by class (matplotlib, off-screen)."""

from __future__ import annotations

import numpy as np

from .classes import CLASS_COLORS, OTHER_COLOR


def render_classes(results, path, *, title=None, elev=35.0, azim=-60.0, size=(10, 8), dpi=120):
    """Write a PNG of the buildings of ``results`` (Segmentations) coloured by class.

    All buildings are drawn in one metric frame (``vertices + origin`` relative to
    the first building's origin), so a neighbourhood appears as laid out.
    """
    from .errors import require

    matplotlib = require("matplotlib", "plot", "drawing a picture (--png)")
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.patches import Patch
    from mpl_toolkits.mplot3d.art3d import Poly3DCollection

    results = list(results)
    if not results:
        raise ValueError("nothing to render: no segmented building")
    base = results[0].mesh.origin
    fig = plt.figure(figsize=size, dpi=dpi)
    ax = fig.add_subplot(projection="3d")
    lo, hi = np.full(3, np.inf), np.full(3, -np.inf)
    light = np.array([0.3, -0.5, 0.8])
    light /= np.linalg.norm(light)
    seen = set()
    tris, colors = [], []
    for seg in results:
        m = seg.mesh
        tri = m.vertices[m.faces] + (m.origin - base)
        cols = np.array([matplotlib.colors.to_rgb(CLASS_COLORS.get(c, OTHER_COLOR)) for c in seg.classes])
        shade = 0.55 + 0.45 * np.clip(seg.normals @ light, 0, 1)
        # seen from above, faces pointing down are hidden: leaving them out spares
        # matplotlib's painter's algorithm from drawing them over walls
        visible = seg.normals[:, 2] > -0.5 if elev > 0 else np.ones(len(tri), bool)
        tris.append(tri[visible])
        colors.append((cols * shade[:, None])[visible])
        lo, hi = np.minimum(lo, tri.reshape(-1, 3).min(0)), np.maximum(hi, tri.reshape(-1, 3).max(0))
        seen.update(seg.classes.tolist())
    # one collection, so faces of all buildings are depth-sorted together
    ax.add_collection3d(
        Poly3DCollection(
            np.concatenate(tris), facecolors=np.concatenate(colors), edgecolors=(0, 0, 0, 0.15), linewidths=0.2
        )
    )
    ext = np.maximum(hi - lo, 1e-9)
    ax.set_xlim(lo[0], hi[0])
    ax.set_ylim(lo[1], hi[1])
    ax.set_zlim(lo[2], hi[2])
    ax.set_box_aspect(ext, zoom=1.1)  # true proportions
    ax.view_init(elev=elev, azim=azim)
    ax.set_axis_off()
    handles = [Patch(color=CLASS_COLORS.get(k, OTHER_COLOR), label=k) for k in CLASS_COLORS if k in seen]
    handles += [Patch(color=OTHER_COLOR, label=k) for k in sorted(seen - set(CLASS_COLORS))]
    ax.legend(handles=handles, loc="upper left")
    if title:
        ax.set_title(title)
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)
    return path
