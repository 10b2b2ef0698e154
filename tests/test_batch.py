"""Batch runs: pickling across processes, member ranges of large CityGML files, a
process pool whose output equals the in-process run, failures recorded per building."""

from __future__ import annotations

import multiprocessing
import os
import pickle

import numpy as np
import pyogrio
import pytest
import shapely

import citymesh_seg as cms
from citymesh_seg import batch
from citymesh_seg.cli import main
from citymesh_seg.io.citygml.members import member_ranges
from citymesh_seg.segment import Cancelled

NRW = "citygml/nrw/LoD2_32_280_5657_1_NW.gml"


def _same_mesh(a, b) -> None:
    assert a.id == b.id and a.crs == b.crs and a.source_crs == b.source_crs
    for name in ("vertices", "faces", "origin", "face_polygon", "truth", "truth_surface"):
        x, y = getattr(a, name), getattr(b, name)
        assert (x is None) == (y is None), name
        if x is not None:
            assert np.array_equal(x, y) and x.dtype == y.dtype, name
    assert dict(a.attributes) == dict(b.attributes) and a.skipped == b.skipped
    assert len(a.polygons) == len(b.polygons)
    for p, q in zip(a.polygons, b.polygons):
        assert (p.id, p.truth, p.truth_surface) == (q.id, q.truth, q.truth_surface)
        assert all(np.array_equal(r, s) for r, s in zip(p.rings, q.rings))


@pytest.mark.parametrize("name", ["neighbourhood.gml", "neighbourhood.city.json", "neighbourhood.dae"])
def test_meshes_pickle_to_equal_read_only_objects(sample_dir, name):
    for mesh in list(cms.read(str(sample_dir / name)))[:4]:
        _ = mesh.face_flip, mesh.face_adjacency  # caches are not shipped
        back = pickle.loads(pickle.dumps(mesh))
        _same_mesh(mesh, back)
        assert "face_flip" not in back.__dict__ and np.array_equal(back.face_flip, mesh.face_flip)
        for arr in (back.vertices, back.faces, back.origin, back.face_polygon, back.polygons[0].rings[0]):
            assert not arr.flags.writeable
        with pytest.raises(TypeError):
            back.attributes["x"] = 1


def test_member_ranges_read_the_same_buildings_as_the_whole_file(data_dir):
    for rel in (NRW, "citygml/potsdam/Potsdam_LoD1.gml"):
        path = str(data_dir / rel)
        whole = list(cms.read(path))
        ranges = member_ranges(path, 100_000)
        assert ranges is not None and len(ranges) >= 5
        assert all(a < b for a, b in ranges) and all(b == c for (_, b), (c, _) in zip(ranges, ranges[1:]))
        parts = [m for a, b in ranges for m in cms.read(path, byte_range=(a, b))]
        assert [m.id for m in parts] == [m.id for m in whole]
        for x, y in zip(whole, parts):
            _same_mesh(x, y)


def test_small_and_compressed_files_are_one_chunk(sample_dir, tmp_path):
    import gzip

    gml = sample_dir / "neighbourhood.gml"
    assert member_ranges(gml, 1 << 20) is None  # smaller than two chunks
    gz = tmp_path / "n.gml.gz"
    gz.write_bytes(gzip.compress(gml.read_bytes()))
    assert member_ranges(gz, 100) is None
    chunks = batch.plan_chunks([str(gml), str(gz)], jobs=2, chunk_bytes=2_000)
    assert [c.byte_range is None for c in chunks].count(True) == 1  # the .gz only
    assert sum(c.nbytes for c in chunks if c.path == str(gml)) < gml.stat().st_size


def test_pool_gives_the_in_process_result(data_dir):
    """jobs=2 over member ranges: the same buildings, labels and classes in the same order."""
    job = batch.Job(method="kmeans++")
    path = str(data_dir / NRW)
    one = [r for c in batch.run([path], job, jobs=1, chunk_bytes=150_000) for r in c.results]
    chunks = list(batch.run([path], job, jobs=2, chunk_bytes=150_000))
    two = [r for c in chunks for r in c.results]
    assert len(chunks) >= 5 and [c.chunk.index for c in chunks] == list(range(len(chunks)))
    assert [r.building_id for r in two] == [r.building_id for r in one] and len(one) == 113
    for a, b in zip(one, two):
        assert np.array_equal(a.labels, b.labels) and np.array_equal(a.classes, b.classes)
        np.testing.assert_array_equal(a.confidence, b.confidence)
    assert not multiprocessing.active_children()


def test_cli_jobs_output_equals_jobs_1(data_dir, tmp_path):
    """Several files through the pool: equal attribute tables and geometries."""
    inputs = [str(data_dir / NRW), str(data_dir / "citygml/potsdam/Potsdam_LoD1.gml")]
    out = {}
    for jobs in ("1", "2"):
        out[jobs] = tmp_path / f"j{jobs}.gpkg"
        assert main(["segment", *inputs, "-o", str(out[jobs]), "--jobs", jobs]) == 0
    a, b = (pyogrio.read_dataframe(out[j]) for j in ("1", "2"))
    assert len(a) > 200 and list(a.columns) == list(b.columns)
    assert a.drop(columns="geometry").equals(b.drop(columns="geometry"))
    assert all(g.equals_exact(h, 1e-9) for g, h in zip(a.geometry, b.geometry))


@pytest.mark.parametrize("level", ["segment", "polygon", "face"])
def test_layer_prepared_in_a_worker_equals_the_layer_made_in_the_parent(data_dir, level):
    """A pool's workers make each building's features (``Job.layer_level``,
    ``prepare_layer``) and the parent only transforms them: after pickling, the layer
    equals the one made from scratch, in the input CRS and in WGS 84 (the azimuths
    are turned in the parent)."""
    from citymesh_seg.io.vector import to_geodataframe
    from citymesh_seg.io.vector_columns import prepare_layer

    segs = [r for c in batch.run([str(data_dir / NRW)], batch.Job(method="kmeans++")) for r in c.results][:30]
    shipped = pickle.loads(pickle.dumps(segs))
    for s in shipped:
        prepare_layer(s, level)
    shipped = pickle.loads(pickle.dumps(shipped))
    assert all(s.derived(("layer", level)) is not None for s in shipped)
    for to_crs in (None, "EPSG:4326"):
        a, b = to_geodataframe(segs, level=level, to_crs=to_crs), to_geodataframe(shipped, level=level, to_crs=to_crs)
        assert len(a) > 30 and a.drop(columns="geometry").equals(b.drop(columns="geometry"))
        assert all(g.equals_exact(h, 0) for g, h in zip(a.geometry, b.geometry, strict=True))
    with pytest.raises(ValueError, match="layer_level"):
        batch.Job(layer_level="segments").check()


def test_failures_are_recorded_per_file_and_building(sample_dir, tmp_path):
    bad = tmp_path / "broken.gml"
    bad.write_text("<core:CityModel xmlns:core='http://www.opengis.net/citygml/2.0'><oops></core:CityModel>")
    job = batch.Job(method="kmeans++", k=40)  # more segments than a small building's faces
    items = list(batch.iter_buildings(batch.run([str(bad), str(sample_dir / "neighbourhood.gml")], job)))
    fails = [i for i in items if isinstance(i, batch.Failure)]
    done = [i for i in items if not isinstance(i, batch.Failure)]
    assert fails[0].file == str(bad) and fails[0].building_id is None and fails[0].stage == "read"
    assert "not well-formed" in fails[0].message
    seg_fails = [f for f in fails if f.stage == "segment"]
    assert seg_fails and all("n_segments=40" in f.message for f in seg_fails)
    assert len(done) + len(seg_fails) == 15  # every building: a result or a failure
    assert all(r.mesh.n_faces >= 40 for r in done)


def test_bad_job_fails_before_reading(tmp_path):
    missing = str(tmp_path / "nope.gml")
    for job in (
        batch.Job(method="nope"),
        batch.Job(params={"w1": None}, method="sharp-vertex"),
        batch.Job(reader_options={"lodd": 2}),
    ):
        with pytest.raises(ValueError):
            next(batch.run([missing], job))


def test_cancel_terminates_the_workers(sample_dir):
    src = str(sample_dir / "neighbourhood.gml")
    calls = []

    def progress(fraction, message):
        calls.append(fraction)
        return len(calls) < 2

    with pytest.raises(Cancelled):
        list(batch.run([src] * 6, batch.Job(), jobs=2, progress=progress))
    assert not multiprocessing.active_children()


@pytest.mark.parametrize(("suffix", "level"), [(".gpkg", None), (".fgb", "polygon"), (".gml", None)])
def test_cli_workers_make_the_layer_at_the_writers_level(sample_dir, tmp_path, monkeypatch, suffix, level):
    """The pool's workers make the GIS features at the level the writer uses, its
    default (segment) included; for a city-model output they make none."""
    seen, real = [], batch.run

    def spy(paths, job, **kw):
        seen.append(job.layer_level)
        return real(paths, job, **kw)

    monkeypatch.setattr(batch, "run", spy)
    args = [str(sample_dir / "neighbourhood.gml"), "-o", str(tmp_path / f"o{suffix}"), "--jobs", "1"]
    assert main(["segment", *args] + (["--level", level] if level else [])) == 0
    assert seen == [None if suffix == ".gml" else (level or "segment")]


def test_worker_modules_import_and_name_the_method():
    """The forkserver's preload: every module imports (the forkserver would skip one
    that does not and stop at one that raises), and the method's own is among them."""
    import importlib

    mods = batch.worker_modules(batch.Job(method="spectral"))
    assert "citymesh_seg.segment.spectral" in mods
    for m in mods:
        importlib.import_module(m)


def test_default_jobs_is_the_usable_cores():
    assert batch.default_jobs() == len(os.sched_getaffinity(0))


def test_cli_lists_failures_in_an_errors_layer_or_csv(sample_dir, tmp_path, capsys):
    """GeoPackage: a non-spatial "errors" layer in the output; other formats: OUT.errors.csv.
    A clean run leaves no list of an earlier run behind."""
    import csv

    bad = tmp_path / "broken.gml"
    bad.write_text("<core:CityModel xmlns:core='http://www.opengis.net/citygml/2.0'><oops></core:CityModel>")
    good = str(sample_dir / "neighbourhood.gml")
    for name in ("o.gpkg", "o.geojson"):
        out = tmp_path / name
        assert main(["segment", str(bad), good, "-o", str(out), "--k", "40"]) == 1
        if name.endswith(".gpkg"):
            rows = pyogrio.read_dataframe(out, layer="errors").to_dict("records")
            listed = f"{out} (layer errors)"
        else:
            rows = list(csv.DictReader(open(f"{out}.errors.csv", encoding="utf-8")))
            listed = f"{out}.errors.csv"
        assert rows[0]["file"] == str(bad) and rows[0]["stage"] == "read" and rows[0]["building_id"] == ""
        seg = [r for r in rows if r["stage"] == "segment"]
        assert seg and all(r["file"] == good and "n_segments=40" in r["message"] for r in seg)
        n_written = pyogrio.read_dataframe(out, layer=0)["building_id"].nunique()
        assert n_written + len(seg) == 15
        assert f"{len(rows)} failed: listed in {listed}" in capsys.readouterr().err
        assert main(["segment", good, "-o", str(out)]) == 0  # a clean run: no stale list
        assert not os.path.exists(f"{out}.errors.csv")
        if name.endswith(".gpkg"):
            assert [n for n, _ in pyogrio.list_layers(out)] == ["segments"]


def test_geopackage_stream_equals_the_one_shot_layer(data_dir, tmp_path, monkeypatch):
    """Appended in small batches, the layer has the features, columns, CRS of the one-shot writer."""
    from citymesh_seg.io import vector_stream

    results = [r for c in batch.run([str(data_dir / NRW)], batch.Job(method="planar")) for r in c.results]
    monkeypatch.setattr(vector_stream, "BATCH_FACES", 300)
    one, many = tmp_path / "one.gpkg", tmp_path / "many.gpkg"
    cms.save(results, str(one))
    with cms.open_writer(str(many)) as w:
        for i in range(0, len(results), 7):
            w.write(results[i : i + 7])
    a, b = pyogrio.read_dataframe(one), pyogrio.read_dataframe(many)
    assert len(a) == len(b) > 300 and list(a.columns) == list(b.columns)
    assert a.drop(columns="geometry").equals(b.drop(columns="geometry"))
    assert all(g.equals_exact(h, 1e-9) for g, h in zip(a.geometry, b.geometry))
    assert pyogrio.read_info(one)["crs"] == pyogrio.read_info(many)["crs"]


def test_geopackage_stream_abort_leaves_nothing(sample_dir, tmp_path):
    results = [r for c in batch.run([str(sample_dir / "neighbourhood.gml")], batch.Job()) for r in c.results]
    out = tmp_path / "x.gpkg"
    with pytest.raises(RuntimeError):
        with cms.open_writer(str(out)) as w:
            w.write(results[:3])
            raise RuntimeError("stop")
    assert list(tmp_path.iterdir()) == []


@pytest.mark.parametrize("suffix, to_crs", [(".fgb", None), (".geojson", None), (".geojson", "EPSG:4326")])
def test_geojson_and_flatgeobuf_streams_equal_the_one_shot_layers(data_dir, tmp_path, monkeypatch, suffix, to_crs):
    """GeoJSON / FlatGeobuf are staged in a GeoPackage batch by batch and copied as
    one Arrow stream on close: the file equals the one-shot writer's (GeoJSON byte for
    byte, RFC 7946 in WGS 84 included), and neither the stage nor a temporary is left."""
    from citymesh_seg.io import vector_stream

    results = [r for c in batch.run([str(data_dir / NRW)], batch.Job(method="kmeans++")) for r in c.results]
    monkeypatch.setattr(vector_stream, "BATCH_FACES", 500)
    (tmp_path / "one").mkdir(), (tmp_path / "many").mkdir()
    one, many = tmp_path / "one" / f"nrw{suffix}", tmp_path / "many" / f"nrw{suffix}"
    cms.save(results, str(one), to_crs=to_crs)
    with cms.open_writer(str(many), to_crs=to_crs) as w:
        assert isinstance(w, vector_stream.StagedLayerStream) and not hasattr(w, "add_failures")
        for i in range(0, len(results), 7):
            w.write(results[i : i + 7])
    a, b = pyogrio.read_dataframe(one), pyogrio.read_dataframe(many)
    assert len(a) == len(b) > 500 and a.drop(columns="geometry").equals(b.drop(columns="geometry"))
    assert all(g.equals_exact(h, 0) for g, h in zip(a.geometry, b.geometry, strict=True))
    ia, ib = pyogrio.read_info(one), pyogrio.read_info(many)
    assert (ia["crs"], ia["layer_name"]) == (ib["crs"], ib["layer_name"]) == (ia["crs"], "nrw")
    if suffix == ".geojson":
        assert one.read_bytes() == many.read_bytes()
        assert (b'"crs"' in many.read_bytes()[:400]) == (to_crs is None)  # RFC 7946 has no crs member
    assert [p.name for p in (tmp_path / "many").iterdir()] == [many.name]


def test_staged_stream_abort_leaves_nothing(sample_dir, tmp_path, monkeypatch):
    from citymesh_seg.io import vector_stream

    results = [r for c in batch.run([str(sample_dir / "neighbourhood.gml")], batch.Job()) for r in c.results]
    monkeypatch.setattr(vector_stream, "BATCH_FACES", 20)
    with pytest.raises(RuntimeError):
        with cms.open_writer(str(tmp_path / "x.fgb")) as w:
            w.write(results[:3])
            assert any(p.name.endswith(".stage.gpkg") for p in tmp_path.iterdir())  # batches went to the stage
            w.write(results[3:])
            raise RuntimeError("stop")
    assert list(tmp_path.iterdir()) == []


def test_segmentations_pickle_to_equal_read_only_objects(sample_dir):
    results = [
        r for c in batch.run([str(sample_dir / "neighbourhood.gml")], batch.Job(method="planar")) for r in c.results
    ][:3]
    for seg in results:
        _ = seg.segments
        back = pickle.loads(pickle.dumps(seg))
        _same_mesh(seg.mesh, back.mesh)
        assert (back.method, back.params) == (seg.method, seg.params) and "segments" not in back.__dict__
        for name in ("labels", "classes", "confidence", "normals"):
            a, b = getattr(seg, name), getattr(back, name)
            assert np.array_equal(a, b) and a.dtype == b.dtype and not b.flags.writeable
        for key, val in seg.segments.items():
            np.testing.assert_array_equal(back.segments[key], val)


@pytest.fixture(scope="module")
def dask_cluster():
    distributed = pytest.importorskip("distributed")
    cluster = distributed.LocalCluster(
        n_workers=2, threads_per_worker=1, processes=True, host="127.0.0.1", dashboard_address=None, silence_logs=40
    )
    yield cluster
    cluster.close()


def test_dask_cluster_gives_the_local_result(dask_cluster, data_dir, tmp_path):
    """The same chunks as tasks of a Dask cluster on 127.0.0.1: equal results, parts removed."""
    job = batch.Job(method="kmeans++")
    path = str(data_dir / NRW)
    local = [r for c in batch.run([path], job, jobs=1, chunk_bytes=300_000) for r in c.results]
    parts = tmp_path / "parts"
    remote = [
        r
        for c in batch.run(
            [path], job, jobs=2, chunk_bytes=300_000, scheduler=dask_cluster.scheduler_address, parts_dir=parts
        )
        for r in c.results
    ]
    assert [r.building_id for r in remote] == [r.building_id for r in local] and len(local) == 113
    for a, b in zip(local, remote):
        assert np.array_equal(a.labels, b.labels) and np.array_equal(a.classes, b.classes)
    assert not parts.exists()


def test_cli_scheduler_writes_the_local_layer(dask_cluster, data_dir, tmp_path, monkeypatch):
    from citymesh_seg.io.vector_stream import _BatchedLayer

    taken, real = [], _BatchedLayer.append_part
    monkeypatch.setattr(_BatchedLayer, "append_part", lambda self, part: taken.append(real(self, part)) or taken[-1])
    src = str(data_dir / "citygml/potsdam/Potsdam_LoD1.gml")
    a, b = tmp_path / "local.gpkg", tmp_path / "dask.gpkg"
    assert main(["segment", src, "-o", str(a), "--jobs", "1"]) == 0
    assert main(["segment", src, "-o", str(b), "--scheduler", dask_cluster.scheduler_address]) == 0
    x, y = pyogrio.read_dataframe(a, fid_as_index=True), pyogrio.read_dataframe(b, fid_as_index=True)
    assert len(x) > 50 and x.drop(columns="geometry").equals(y.drop(columns="geometry"))
    # the task wrote its chunk's features to a part GeoPackage, which the client appended
    assert (shapely.to_wkb(x.geometry.values) == shapely.to_wkb(y.geometry.values)).all() and taken == [True]
    assert sorted(p.name for p in tmp_path.iterdir()) == ["dask.gpkg", "local.gpkg"]


def test_resume_skips_the_chunks_done_before_an_interruption(data_dir, tmp_path, monkeypatch):
    from citymesh_seg.resume import Parts

    path = str(data_dir / NRW)
    job = batch.Job(method="planar")
    ref = [r for c in batch.run([path], job, chunk_bytes=200_000) for r in c.results]
    parts = Parts(tmp_path / "o.gpkg.parts", job)
    calls = []
    real = batch.run_chunk

    def counted(chunk, job, progress=None, first=0):
        calls.append(chunk.index)
        if len(calls) == 4:
            raise KeyboardInterrupt  # the run is interrupted in its 4th chunk
        return real(chunk, job, progress, first)

    monkeypatch.setattr(batch, "run_chunk", counted)
    with pytest.raises(KeyboardInterrupt):
        list(batch.run([path], job, chunk_bytes=200_000, resume=parts))
    assert len(list((tmp_path / "o.gpkg.parts").glob("*.key"))) == 3
    calls.clear()
    monkeypatch.setattr(
        batch, "run_chunk", lambda c, j, p=None, first=0: (calls.append(c.index), real(c, j, p, first))[1]
    )
    again = [r for c in batch.run([path], job, chunk_bytes=200_000, resume=parts) for r in c.results]
    n_chunks = len(batch.plan_chunks([path], chunk_bytes=200_000))
    assert calls == list(range(3, n_chunks))  # the first three were loaded
    assert [r.building_id for r in again] == [r.building_id for r in ref]
    assert all(np.array_equal(a.labels, b.labels) for a, b in zip(ref, again))
    # another Job (or changed input bytes) does not reuse them
    other = Parts(tmp_path / "o.gpkg.parts", batch.Job(method="kmeans++"))
    assert other.load(batch.plan_chunks([path], chunk_bytes=200_000)[0]) is None


def test_cli_resume_removes_the_parts_once_written(sample_dir, tmp_path):
    out = tmp_path / "o.gpkg"
    assert main(["segment", str(sample_dir / "neighbourhood.gml"), "-o", str(out), "--resume"]) == 0
    assert sorted(p.name for p in tmp_path.iterdir()) == ["o.gpkg"]


def test_cli_writes_cityjsonseq(data_dir, tmp_path):
    """-o OUT.city.jsonl (or --format cityjsonseq): one CityJSONFeature per line, read back whole."""
    src = str(data_dir / "citygml/potsdam/Potsdam_LoD1.gml")
    out = tmp_path / "o.city.jsonl"
    assert main(["segment", src, "-o", str(tmp_path / "o"), "--format", "cityjsonseq", "--jobs", "2"]) == 0
    lines = out.read_text(encoding="utf-8").splitlines()
    back = list(cms.read(str(out)))
    n_read = len(list(cms.read(src)))
    assert len(back) == n_read == len(lines) - 1 > 50
    assert all('"CityJSONFeature"' in ln for ln in lines[1:])
    assert {c for m in back for c in m.truth} >= {"RoofSurface", "WallSurface"}


def test_member_scan_finds_tags_across_block_boundaries(data_dir, monkeypatch):
    from citymesh_seg.io.citygml import members

    path = str(data_dir / NRW)
    ref = members.member_ranges(path, 50_000)
    for block in (997, 4096, 65_536):  # tags cut by block ends at many places
        monkeypatch.setattr(members, "_SCAN_BLOCK", block)
        assert members.member_ranges(path, 50_000) == ref
    with open(path, "rb") as f:
        starts = members._member_starts(f, 0, os.path.getsize(path))
    assert len(starts) == open(path, "rb").read().count(b"<core:cityObjectMember")
