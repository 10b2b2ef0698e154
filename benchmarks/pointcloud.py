"""Point clouds (issue 14): citymesh ``planar`` on points against Open3D alone, the
AHN3 tile of Delft, and bad inputs.

    .venv/bin/python benchmarks/pointcloud.py [--quick] [--buildings 20] [--png PATH]
        [--parts grid,ahn3,bad,methods]

**grid** -- labelled clouds sampled (``cloud.sample.sample_mesh``) from the
first ``--buildings`` labelled LoD2 buildings (with truth) of the NRW tile and
of the Berlin sample, at 4, 10 and 25 points/m2, with Gaussian noise of 0, 2
and 5 cm, airborne-like (wall points kept with probability 0.2) and
terrestrial-like (all kept); seeds fixed per cell and building. Per cell and
method:

* *accuracy*: share of the points whose truth is RoofSurface / WallSurface /
  GroundSurface that get their class (pooled over the buildings);
* *RI err*: Rand Index error of the segments of the roof points (truth
  RoofSurface) against their source surface (``truth_surface``), mean over the
  buildings with at least two roof points; a point in no segment is a segment
  of its own;
* *slope<=2*: share of the roof points whose segment plane's slope is within 2
  degrees of their source face's (from ``point_attributes["truth_normal"]``); a
  point in no segment (no slope) is not within;
* *cpu s/100k*: CPU seconds of this process (``time.process_time``) per
  100 000 points, both methods single-threaded (``OMP_NUM_THREADS=1`` unless
  set): the 2 cores are shared, wall times swing with others' load. The
  cloud's normals and neighbours are computed inside each method's time
  (nothing is shared); both run once on a small cloud before the grid (imports).
* *points*: points in the cell's clouds (all classes).

Methods: **citymesh** = ``segment_points(cloud, "planar")`` with its defaults.
**Open3D** (the anchor, Open3D alone): normals from ``estimate_normals`` with
``KDTreeSearchParamKNN(16)``, oriented as ``points.orient_normals`` does (up,
walls outward from the x, y centroid of the points); per point the normal
rule: elevation of the normal above the horizontal below 10 degrees is
WallSurface, else RoofSurface, except GroundSurface for a point whose normal
is within 10 degrees of vertical and whose z is within 0.5 m of the building's
lowest point. Segments: Open3D's ``segment_plane(distance_threshold=0.15,
ransac_n=3, num_iterations=1000)`` on all the building's points, iterated on
the points not yet taken until fewer than 20 remain or a plane has fewer than
20 inliers (Open3D's random seed fixed to 0 per building); a point's slope is
that of its plane, points left over have none.

Targets (issue 14), checked on the cells at 10 points/m2 and 2 cm noise:
accuracy >= 0.99, RI err <= 0.10, slope<=2 >= 0.90.

**ahn3** -- ``citymesh-seg segment ahn3_cropped_1.laz --crs EPSG:7415
--footprints bgt_pand.sqlite -o OUT.gpkg --method planar`` timed as a
command (interpreter start and imports included, default ``--jobs``); points
per building from ``citymesh_seg.io.read`` with the same footprints; roof
facets (the GeoPackage's RoofSurface features) with their count, area,
area-weighted slope and area per azimuth sector; a PNG of the roof facets in
plan coloured by azimuth (cyclic colormap "twilight"; facets flatter than
``FLAT_DEG`` hatched).

**methods** -- every point method (planar, kmeans++, spectral, sharp-vertex) on
the cell of 10 points/m2, 2 cm, terrestrial-like: Rand Index error of all
points' segments against their source surfaces, accuracy, segments per
building, CPU time (see :func:`methods`).

**bad** -- a LAS without CRS, an empty LAS, one point, 100 collinear points,
an XYZ file with NaN coordinates (LAS stores integers: it cannot hold NaN) and
the AHN3 LAZ cut to half its bytes, each through ``citymesh-seg segment`` in
a temporary folder: exit code and first error line, and whether Python
printed a traceback (it must not).
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

os.environ.setdefault("OMP_NUM_THREADS", "1")  # both methods on one core (Open3D's OpenMP too)

import citymesh_seg as cms  # noqa: E402
from citymesh_seg.cloud import segment_points  # noqa: E402
from citymesh_seg.cloud.sample import sample_mesh  # noqa: E402
from citymesh_seg.evaluate import rand_index_error  # noqa: E402
from citymesh_seg.points import K_NEIGHBOURS, orient_normals  # noqa: E402

DATA = Path(os.environ.get("CITYMESH_SHARED", Path(__file__).resolve().parents[2] / "shared")) / "data"
FILES = ("citygml/nrw/LoD2_32_280_5657_1_NW.gml", "citygml/berlin/berlin_open_data_sample_data.citygml")
AHN3 = DATA / "pointcloud/ahn3_delft/ahn3_cropped_1.laz"
BGT = DATA / "pointcloud/ahn3_delft/bgt_pand.sqlite"
ROOF, WALL, GROUND = "RoofSurface", "WallSurface", "GroundSurface"
MAIN = (ROOF, WALL, GROUND)
DENSITIES = (4, 10, 25)
NOISES = (0.0, 0.02, 0.05)
ACQUISITIONS = (("airborne", 0.2), ("terrestrial", 1.0))
#: the anchor's rules (degrees, metres, points), see the module docstring
WALL_DEG, GROUND_DEG, GROUND_TOL = 10.0, 10.0, 0.5
RANSAC = {"distance_threshold": 0.15, "ransac_n": 3, "num_iterations": 1000}
MIN_INLIERS = 20
#: AHN3 roof facets below this slope (degrees) count as flat: no azimuth sector, hatched
FLAT_DEG = 5.0
TARGETS = {"accuracy": (">=", 0.99), "ri": ("<=", 0.10), "slope": (">=", 0.90)}


def cli() -> list[str]:
    exe = Path(sys.executable).with_name("citymesh-seg")
    return [str(exe)] if exe.exists() else [sys.executable, "-m", "citymesh_seg.cli"]


def write_las(path, xyz, crs=None, classification=6, scale=0.001):
    """A LAS 1.4 file (point format 6) of ``xyz`` (n, 3) real coordinates, every point of
    ASPRS ``classification``; ``crs`` (anything pyproj takes) in the header or none."""
    import laspy

    xyz = np.asarray(xyz, np.float64).reshape(-1, 3)
    header = laspy.LasHeader(point_format=6, version="1.4")
    header.offsets = np.floor(xyz.min(axis=0)) if len(xyz) else np.zeros(3)
    header.scales = np.full(3, scale)
    if crs is not None:
        import pyproj

        header.add_crs(pyproj.CRS(crs))
    las = laspy.LasData(header)
    las.x, las.y, las.z = xyz[:, 0], xyz[:, 1], xyz[:, 2]
    las.classification = np.full(len(xyz), classification, np.uint8)
    las.write(str(path))


# ----------------------------------------------------------------------- methods
def run_citymesh(cloud):
    """(classes (n,), labels (n,) -1: none, slope (n,) deg NaN: none)."""
    res = segment_points(cloud, "planar")
    return res.classes, res.labels, res.slope


def run_open3d(cloud):
    """The anchor (module docstring): Open3D normals + the normal rule, iterated RANSAC."""
    import open3d as o3d

    p = np.array(cloud.points, np.float64)  # Open3D wants a writeable array
    pc = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(p))
    pc.estimate_normals(o3d.geometry.KDTreeSearchParamKNN(K_NEIGHBOURS))
    nrm = orient_normals(np.asarray(pc.normals), p)
    phi = np.degrees(np.arcsin(np.clip(np.abs(nrm[:, 2]), 0.0, 1.0)))
    classes = np.where(phi < WALL_DEG, WALL, ROOF).astype("<U13")
    classes[(phi > 90.0 - GROUND_DEG) & (p[:, 2] <= p[:, 2].min() + GROUND_TOL)] = GROUND
    labels = np.full(len(p), -1, np.int64)
    slope = np.full(len(p), np.nan)
    rest = np.arange(len(p))
    o3d.utility.random.seed(0)
    k = 0
    while len(rest) >= MIN_INLIERS:
        sub = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(p[rest]))
        model, inliers = sub.segment_plane(**RANSAC)
        if len(inliers) < MIN_INLIERS:
            break
        inl = rest[np.asarray(inliers, np.int64)]
        a, b, c, _ = model
        labels[inl] = k
        slope[inl] = np.degrees(np.arccos(min(abs(c) / (np.sqrt(a * a + b * b + c * c) or 1.0), 1.0)))
        rest = np.setdiff1d(rest, inl, assume_unique=True)
        k += 1
    return classes, labels, slope


METHODS = {"citymesh": run_citymesh, "Open3D": run_open3d}


# ----------------------------------------------------------------------- scores
def source_slope(cloud) -> np.ndarray:
    """(n,) degrees from horizontal of the face each point was sampled from."""
    tn = np.asarray(cloud.point_attributes["truth_normal"])
    norm = np.linalg.norm(tn, axis=1)
    return np.degrees(np.arccos(np.clip(np.abs(tn[:, 2]) / np.where(norm > 0, norm, 1.0), 0.0, 1.0)))


def score(cloud, classes, labels, slope):
    """(main points, correct, roof points, roof points within 2 deg, RI error or None)."""
    truth = cloud.truth
    main = np.isin(truth, MAIN)
    roof = truth == ROOF
    within = np.abs(slope[roof] - source_slope(cloud)[roof]) <= 2.0  # NaN: False
    ri = None
    if roof.sum() >= 2:
        lab = labels[roof]
        lab = np.where(lab >= 0, lab, -1 - np.arange(len(lab)))  # unassigned: singletons
        ri = rand_index_error(lab, cloud.truth_surface[roof])
    return int(main.sum()), int((classes[main] == truth[main]).sum()), int(roof.sum()), int(within.sum()), ri


def labelled_buildings(n_per_file):
    out = []
    for f in FILES:
        ms = [m for m in cms.read(DATA / f) if m.truth is not None and np.isin(m.truth, MAIN).any()]
        out += ms[:n_per_file]
    return out


def run_cell(meshes, density, noise, wall_keep, cell):
    """{method: dict of the cell's figures}, and the number of points."""
    tot = {m: np.zeros(4) for m in METHODS}
    ris = {m: [] for m in METHODS}
    secs = dict.fromkeys(METHODS, 0.0)
    n_points = 0
    for i, mesh in enumerate(meshes):
        cloud = sample_mesh(mesh, density, noise, wall_keep, rng=[cell, i])
        if cloud.n_points < 3:
            continue
        n_points += cloud.n_points
        for name, fn in METHODS.items():
            fresh = cloud.replace()  # no cached normals / neighbours from the other method
            t0 = time.process_time()
            out = fn(fresh)
            secs[name] += time.process_time() - t0
            *counts, ri = score(cloud, *out)
            tot[name] += counts
            if ri is not None:
                ris[name].append(ri)
    res = {}
    for name in METHODS:
        m, ok, r, w = tot[name]
        res[name] = {
            "accuracy": ok / m if m else np.nan,
            "ri": float(np.mean(ris[name])) if ris[name] else np.nan,
            "slope": w / r if r else np.nan,
            "time": secs[name] / max(n_points, 1) * 1e5,
        }
    return res, n_points


def met(value, target) -> bool:
    op, bound = target
    return bool(value >= bound) if op == ">=" else bool(value <= bound)


def grid(n_per_file, densities):
    t_all = time.perf_counter()
    meshes = labelled_buildings(n_per_file)
    warm = sample_mesh(meshes[0], 4, 0.0, 1.0, rng=0)
    for fn in METHODS.values():
        fn(warm.replace())
    print(
        f"\n## Labelled clouds: {len(meshes)} buildings ({n_per_file} first labelled per file: "
        f"{', '.join(Path(f).name for f in FILES)})\n"
    )
    names = list(METHODS)
    head = ["pts/m2", "noise m", "acquisition", "points"]
    for col in ("accuracy", "RI err", "slope<=2", "cpu s/100k"):
        head += [f"{col} {n}" for n in names]
    print("| " + " | ".join(head) + " |\n|" + "---|" * len(head))
    reference = []
    cell = 0
    for density in densities:
        for noise in NOISES:
            for acq, keep in ACQUISITIONS:
                cell += 1
                res, n = run_cell(meshes, density, noise, keep, cell)
                row = [str(density), f"{noise:.2f}", acq, str(n)]
                for key, fmt in (("accuracy", ".4f"), ("ri", ".3f"), ("slope", ".3f"), ("time", ".2f")):
                    row += [format(res[m][key], fmt) for m in names]
                print("| " + " | ".join(row) + " |", flush=True)
                if density == 10 and noise == 0.02:
                    reference.append((acq, res))
    print()
    for acq, res in reference:
        for key, target in TARGETS.items():
            for m in names:
                v = res[m][key]
                ok = "met" if met(v, target) else "NOT met"
                print(f"target {key} {target[0]} {target[1]} at 10 pts/m2, 2 cm, {acq}: {m} {v:.4f} {ok}")
    print(f"\ngrid: {time.perf_counter() - t_all:.0f} s")


# ----------------------------------------------------------------------- methods
def methods(n_per_file, density=10, noise=0.02):
    """Every point method on the cell ``density`` / ``noise`` (terrestrial-like): the
    Rand Index error of all points' segments against their source surface (a
    point in no segment a singleton), the accuracy (the same planar regions give
    every method its classes), segments per building and CPU s per 100k points."""
    from citymesh_seg.cloud import POINT_METHODS

    meshes = labelled_buildings(n_per_file)
    clouds = [sample_mesh(m, density, noise, 1.0, rng=[99, i]) for i, m in enumerate(meshes)]
    print(f"\n## Every method on points: {len(clouds)} buildings, {density} points/m2, {noise} m noise, terrestrial\n")
    print("| method | RI err (all points) | accuracy | segments / building | cpu s/100k |\n|---|---|---|---|---|")
    n_points = sum(c.n_points for c in clouds)
    for method in POINT_METHODS:
        segment_points(clouds[0].replace(), method, random_state=0)  # imports
        ri, ok, main, segs, secs = [], 0, 0, [], 0.0
        for c in clouds:
            t0 = time.process_time()
            res = segment_points(c.replace().without_truth(), method, random_state=0)
            secs += time.process_time() - t0
            lab = np.where(res.labels >= 0, res.labels, -1 - np.arange(c.n_points))
            ri.append(rand_index_error(lab, c.truth_surface))
            known = np.isin(c.truth, MAIN)
            ok += int((res.classes[known] == c.truth[known]).sum())
            main += int(known.sum())
            segs.append(len(np.unique(res.labels[res.labels >= 0])))
        print(
            f"| {method} | {np.mean(ri):.3f} | {ok / main:.4f} | {np.mean(segs):.1f} | {secs / n_points * 1e5:.2f} |",
            flush=True,
        )


# ----------------------------------------------------------------------- AHN3
def ahn3(tmp: Path, png: Path):
    import geopandas as gpd

    print("\n## AHN3 tile (Delft) with BGT footprints\n")
    counts = np.array([b.n_points for b in cms.io.read(AHN3, crs="EPSG:7415", footprints=BGT)])
    out = tmp / "ahn3.gpkg"
    cmd = cli() + ["segment", str(AHN3), "--crs", "EPSG:7415", "--footprints", str(BGT), "-o", str(out)]
    cmd += ["--method", "planar"]
    t0 = time.perf_counter()
    proc = subprocess.run(cmd, capture_output=True, text=True)
    secs = time.perf_counter() - t0
    print("    " + " ".join(cmd).replace(str(DATA), "$DATA").replace(str(tmp), "$TMP"))
    if proc.returncode:
        print(f"failed ({proc.returncode}): {proc.stderr.strip().splitlines()[-1:]}")
        return
    df = gpd.read_file(out)
    roof = df[df["class"] == ROOF]
    area = roof["area"].to_numpy(float)
    slope = roof["slope"].to_numpy(float)
    az = roof["azimuth"].to_numpy(float)
    print(f"\nbuildings with points: {len(counts)}; in the output: {df['building_id'].nunique()}")
    print(
        f"points per building: min {counts.min()}, median {np.median(counts):.0f}, max {counts.max()} "
        f"(total {counts.sum()})"
    )
    print(f"roof facets: {len(roof)}, total area {area.sum():.1f} m2, median facet {np.median(area):.1f} m2")
    print(f"area-weighted mean slope: {np.average(slope, weights=area):.1f} deg")
    flat = np.isnan(az) | (slope < FLAT_DEG)
    sectors = ["N", "NE", "E", "SE", "S", "SW", "W", "NW"]
    sec = ((az[~flat] + 22.5) % 360 // 45).astype(int)
    share = np.bincount(sec, area[~flat], 8) / area.sum()
    print(
        f"roof area by azimuth: flat (slope < {FLAT_DEG:g} deg) "
        + f"{area[flat].sum() / area.sum():.1%}, "
        + ", ".join(f"{s} {v:.1%}" for s, v in zip(sectors, share))
    )
    print(f"wall polygons: {int((df['class'] == WALL).sum())}")
    print(f"time of the command: {secs:.1f} s ({counts.sum() / secs:.0f} points/s)")
    plot_azimuth(roof, png)
    print(f"PNG: {png}")


def plot_azimuth(roof, png: Path):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.cm import ScalarMappable
    from matplotlib.colors import Normalize

    fig, ax = plt.subplots(figsize=(9, 8))
    flat = roof["azimuth"].isna() | (roof["slope"] < FLAT_DEG)
    if flat.any():
        roof[flat].plot(ax=ax, color="white", edgecolor="0.45", linewidth=0.2, hatch="////")
    norm = Normalize(0.0, 360.0)
    roof[~flat].plot(ax=ax, column="azimuth", cmap="twilight", norm=norm, edgecolor="0.2", linewidth=0.2)
    cb = fig.colorbar(ScalarMappable(norm, "twilight"), ax=ax, shrink=0.8)
    cb.set_label(f"azimuth, deg clockwise from grid north (downhill); hatched: slope < {FLAT_DEG:g} deg")
    cb.set_ticks([0, 90, 180, 270, 360])
    ax.set_title("AHN3 Delft: roof facets (citymesh planar, BGT footprints)")
    ax.set_aspect("equal")
    ax.set_xlabel("x (EPSG:28992, m)")
    ax.set_ylabel("y (m)")
    png.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(png, dpi=130, bbox_inches="tight")
    plt.close(fig)


# ----------------------------------------------------------------------- bad inputs
def gable(n=2000, seed=0):
    """(n, 3) points of a 10 x 8 m gable roof, real coordinates near RD New's."""
    rng = np.random.default_rng(seed)
    x, y = rng.random(n) * 10, rng.random(n) * 8
    z = 6 + 2 * (1 - np.abs(y - 4) / 4)
    return np.column_stack([x + 85000, y + 447000, z])


def message(proc) -> str:
    """The line that says what happened: the first ``failed:`` line, else ``error:``,
    else the first warning, else the summary (first line of stdout)."""
    lines = [ln.strip() for ln in proc.stderr.replace("\r", "\n").splitlines() if ln.strip()]
    lines = [ln for ln in lines if not ln.startswith("[")]  # the progress bar
    for start in ("failed:", "error:", "WARNING", "ERROR", "Traceback"):
        hit = next((ln for ln in lines if ln.startswith(start)), None)
        if hit:
            return hit.replace("|", "/")
    out = proc.stdout.strip().splitlines()
    return (out[0] if out else "").replace("|", "/")


def written(path: Path) -> str:
    """Features per layer of a GeoPackage, e.g. ``segments 2, errors 0``."""
    if not path.exists():
        return "no file"
    import pyogrio

    return ", ".join(f"{lyr} {pyogrio.read_info(path, layer=lyr)['features']}" for lyr, _ in pyogrio.list_layers(path))


def bad_inputs(tmp: Path):
    print("\n## Bad inputs (`citymesh-seg segment IN -o out.gpkg`)\n")
    crs = "EPSG:7415"
    cases = []
    write_las(tmp / "nocrs.las", gable())
    cases.append(("LAS without CRS", "nocrs.las", []))
    write_las(tmp / "empty.las", np.zeros((0, 3)), crs=crs)
    cases.append(("empty LAS (0 points)", "empty.las", []))
    write_las(tmp / "one.las", gable(1), crs=crs)
    cases.append(("one point", "one.las", []))
    cases.append(("one point, --split none", "one.las", ["--split", "none"]))
    t = np.linspace(0, 10, 100)
    write_las(tmp / "line.las", np.column_stack([85000 + t, 447000 + 0.5 * t, 5 + 0.1 * t]), crs=crs)
    cases.append(("100 collinear points", "line.las", []))
    pts = gable(500)
    pts[::50] = np.nan
    np.savetxt(tmp / "nan.xyz", pts, fmt="%.3f")
    cases.append(("NaN coordinates (XYZ, 10 of 500)", "nan.xyz", ["--crs", crs]))
    raw = AHN3.read_bytes()
    (tmp / "truncated.laz").write_bytes(raw[: len(raw) // 2])
    cases.append(("LAZ cut to half its bytes", "truncated.laz", ["--crs", crs, "--footprints", str(BGT)]))
    print("| input | exit code | traceback | features written | message |\n|---|---|---|---|---|")
    problems = []
    for i, (label, name, extra) in enumerate(cases):
        out = tmp / f"{Path(name).stem}_{i}.gpkg"
        cmd = cli() + ["segment", name, "-o", out.name] + extra
        proc = subprocess.run(cmd, cwd=tmp, capture_output=True, text=True)
        tb = "Traceback" in proc.stderr
        if tb:
            problems.append(" ".join(cmd))
        print(f"| {label} | {proc.returncode} | {'YES' if tb else 'no'} | {written(out)} | {message(proc)} |")
    for p in problems:
        print(f"traceback: cd {tmp} && {p}")


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="5 buildings per file, 10 points/m2 only")
    ap.add_argument("--buildings", type=int, default=20, help="labelled buildings per file")
    ap.add_argument("--png", type=Path, default=None, help="picture of the AHN3 roof facets")
    ap.add_argument("--parts", default="grid,ahn3,bad,methods")
    a = ap.parse_args(argv)
    parts = set(a.parts.split(","))
    print("    " + " ".join(["python", "benchmarks/pointcloud.py"] + (argv if argv is not None else sys.argv[1:])))
    with tempfile.TemporaryDirectory(prefix="pointcloud-bench-") as tmp:
        tmp = Path(tmp)
        if "grid" in parts:
            grid(5 if a.quick else a.buildings, (10,) if a.quick else DENSITIES)
        if "ahn3" in parts:
            png = a.png or Path(tempfile.gettempdir()) / "citymesh-pointcloud" / "ahn3_azimuth.png"
            ahn3(tmp, png)
        if "bad" in parts:
            bad_inputs(tmp)
        if "methods" in parts:
            methods(5 if a.quick else a.buildings)


if __name__ == "__main__":
    main()
