"""Peak memory of ``citymesh-seg segment`` on a synthetic cloud of >= 10 million points.

    .venv/bin/python benchmarks/pointcloud_memory.py [--points 10000000] [--density 25]
        [--keep] [--jobs 1]

The cloud: the LoD2 buildings of the NRW tile, copied on a grid (each copy in
its own cell of the largest building's extent plus 10 m, rows and columns in
order) until the copies' points reach ``--points``; each copy sampled anew by
``cloud.sample.sample_mesh`` at ``--density`` points/m2 with 2 cm noise,
airborne-like (wall points kept with probability 0.2), seed = the copy's
number. One LAS 1.4 file (point format 6, every point ASPRS class 6, CRS
EPSG:25832 in the header) and a GeoPackage of the copies' footprints (column
``id``): the union of the source mesh's faces projected to x, y (faces of
zero projected area, the walls, left out), grown by ``FOOTPRINT_BUFFER`` so
that wall points pushed outward by the noise stay in (a real footprint
outlines the walls; the points sampled on them lie on its edge), shifted
with the copy. Both in a temporary folder (``--keep``: kept, its path
printed).

Then ``citymesh-seg segment BIG.las --footprints F.gpkg -o out.gpkg --jobs 1``
in a subprocess: peak resident memory of its process tree (psutil, polled
every ``POLL`` s: the sum over the process and its children) and
``resource.getrusage(RUSAGE_CHILDREN).ru_maxrss`` (the largest child's peak,
as the kernel counted it), wall time and points per second. Target (issue 14):
below 2 GB with ``--jobs 1``.
"""

from __future__ import annotations

import argparse
import resource
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))

from pointcloud import DATA, FILES, cli, write_las  # noqa: E402

import citymesh_seg as cms  # noqa: E402
from citymesh_seg.cloud.sample import sample_mesh  # noqa: E402

CRS = "EPSG:25832"
#: metres the footprints are grown by (module docstring)
FOOTPRINT_BUFFER = 0.3
#: gap between the copies' cells, metres
GAP = 10.0
#: seconds between two memory samples of the child
POLL = 0.05
TARGET_GB = 2.0


def footprint(mesh):
    """shapely Polygon / MultiPolygon in real x, y: the union of the faces projected to
    x, y (zero-area projections left out), grown by ``FOOTPRINT_BUFFER``."""
    import shapely

    tri = (mesh.vertices + mesh.origin)[mesh.faces][:, :, :2]  # (m, 3, 2)
    polys = shapely.polygons(tri)
    polys = polys[shapely.area(polys) > 1e-6]
    return shapely.union_all(polys).buffer(FOOTPRINT_BUFFER)


def make_cloud(folder: Path, n_points: int, density: float):
    """Write ``BIG.las`` and ``F.gpkg`` (module docstring); returns (las, gpkg, points, copies)."""
    import geopandas as gpd
    import shapely

    meshes = list(cms.read(DATA / FILES[0]))
    prints = [footprint(m) for m in meshes]
    lo = np.array([(m.vertices + m.origin).min(axis=0) for m in meshes])
    hi = np.array([(m.vertices + m.origin).max(axis=0) for m in meshes])
    cell = float((hi - lo)[:, :2].max()) + GAP
    per_row = 60
    base = np.array([lo[:, 0].min(), lo[:, 1].min()])
    chunks, ids, geoms = [], [], []
    total = copy = 0
    while total < n_points:
        b = copy % len(meshes)
        mesh = meshes[b]
        cloud = sample_mesh(mesh, density, 0.02, 0.2, rng=copy)
        # the copy's min corner at its cell's corner
        shift = base + cell * np.array([copy % per_row, copy // per_row]) - lo[b, :2]
        xyz = cloud.real_points
        xyz[:, :2] += shift
        chunks.append(xyz)
        ids.append(f"copy{copy}/{mesh.id}")
        geoms.append(shapely.affinity.translate(prints[b], *shift))
        total += len(xyz)
        copy += 1
    las, gpkg = folder / "BIG.las", folder / "F.gpkg"
    xyz = np.concatenate(chunks)
    del chunks
    write_las(las, xyz, crs=CRS)
    gpd.GeoDataFrame({"id": ids}, geometry=geoms, crs=CRS).to_file(gpkg, driver="GPKG")
    return las, gpkg, len(xyz), copy


def peak_rss(proc) -> int:
    """Poll ``proc`` (a Popen) until it ends: the peak of the sum of the resident
    memory of it and its children, bytes."""
    import psutil

    peak = 0
    p = psutil.Process(proc.pid)
    while proc.poll() is None:
        try:
            tree = [p] + p.children(recursive=True)
            rss = 0
            for q in tree:
                try:
                    rss += q.memory_info().rss
                except psutil.Error:
                    pass
            peak = max(peak, rss)
        except psutil.Error:
            pass
        time.sleep(POLL)
    return peak


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--points", type=int, default=10_000_000)
    ap.add_argument("--density", type=float, default=25.0)
    ap.add_argument("--jobs", type=int, default=1)
    ap.add_argument("--method", default="planar")
    ap.add_argument("--keep", action="store_true", help="keep the temporary folder")
    a = ap.parse_args(argv)
    print("    " + " ".join(["python", "benchmarks/pointcloud_memory.py"] + (argv or sys.argv[1:])))
    tmp = Path(tempfile.mkdtemp(prefix="pointcloud-memory-"))
    t0 = time.perf_counter()
    las, gpkg, n, copies = make_cloud(tmp, a.points, a.density)
    print(
        f"\ncloud: {n} points, {copies} building copies of {FILES[0]} at {a.density:g} points/m2 "
        f"(airborne-like), {las.stat().st_size / 1e6:.0f} MB LAS; made in {time.perf_counter() - t0:.0f} s"
    )
    out = tmp / "out.gpkg"
    cmd = cli() + ["segment", las.name, "--footprints", gpkg.name, "-o", out.name, "--jobs", str(a.jobs)]
    cmd += ["--method", a.method]
    print(f"command (in {tmp}):\n    " + " ".join(cmd))
    t0 = time.perf_counter()
    log = open(tmp / "stderr.txt", "w")
    proc = subprocess.Popen(cmd, cwd=tmp, stdout=subprocess.PIPE, stderr=log, text=True)
    peak = peak_rss(proc)
    secs = time.perf_counter() - t0
    log.close()
    stdout = proc.stdout.read()
    maxrss = resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss * 1024  # KiB on Linux
    print(f"exit code {proc.returncode}; summary: {stdout.strip().splitlines()[:1]}")
    if proc.returncode:
        print((tmp / "stderr.txt").read_text()[-2000:])
    print("\n| points | jobs | peak RSS (psutil, tree) | ru_maxrss (largest child) | time | points/s | target |")
    print("|---|---|---|---|---|---|---|")
    ok = "met" if max(peak, maxrss) < TARGET_GB * 1e9 else "NOT met"
    print(
        f"| {n} | {a.jobs} | {peak / 1e9:.2f} GB | {maxrss / 1e9:.2f} GB | {secs:.0f} s | {n / secs:.0f} | "
        f"< {TARGET_GB:g} GB: {ok} |"
    )
    if a.keep:
        print(f"kept: {tmp}")
    else:
        import shutil

        shutil.rmtree(tmp, ignore_errors=True)


if __name__ == "__main__":
    main()
