"""The file suffixes of the format modules, spelled out in a module that imports nothing.

``io`` finds a file's reader or writer with them importing that format's modules
alone, and ``workers.start_workers`` counts a folder's model files with them
before the parent has imported ``io`` (numpy, pyproj). ``tests/test_imports.py``
keeps the tables equal to what the format modules register.
"""

from __future__ import annotations

#: suffix tuple of each ``io`` module that registers readers
READER_SUFFIXES = {
    "citygml": (".gml", ".citygml", ".xml", ".gml.gz", ".citygml.gz", ".xml.gz"),
    "cityjson": (".json", ".city.json", ".jsonl", ".city.jsonl"),
    "collada": (".dae",),
    "kml": (".kml", ".kmz"),
    "meshfile": (".obj", ".off", ".ply", ".stl"),
    "pointcloud": (".las", ".laz", ".pcd", ".xyz"),
    "gislayer": (".gpkg",),
}
#: suffix tuple of each ``io`` module that registers writers
WRITER_SUFFIXES = {
    "citygml": (".gml", ".citygml", ".xml"),
    "cityjson": (".json", ".city.json", ".jsonl", ".city.jsonl"),
    "collada": (".dae",),
    "pointcloud": (".las", ".laz"),
    "vector": (".gpkg", ".geojson", ".fgb"),
    "segfile": (".seg",),
}
#: suffixes read only when a file is named, never found in a folder (a folder's
#: GeoPackages are outputs or footprints far more often than city models)
NAMED_ONLY = (".gpkg",)
#: the suffixes of a folder's files that are read
FOLDER_SUFFIXES = tuple(sorted({s for ss in READER_SUFFIXES.values() for s in ss} - set(NAMED_ONLY)))
