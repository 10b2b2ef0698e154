"""What ``generalize`` derives and its default tolerances, without importing numpy (the
command's parser reads them, and ``citymesh-seg --help`` stays light)."""

#: default tolerances of ``generalize.simplify``: degrees, m², m
ANGLE, MIN_AREA, MAX_DISTANCE = 10.0, 1.0, 0.05
#: ``generalize.facets``: a region whose points lie within this (m) of its plane is projected onto it
PLANARITY = 0.01
#: points closer than this (m) are one point (val3dity's snap tolerance, ``validate.SNAP``)
SNAP = 0.001
#: what ``generalize.derive`` makes (``citymesh-seg generalize --to``)
TARGETS = ("lod1", "lod0", "facets", "simplified")
