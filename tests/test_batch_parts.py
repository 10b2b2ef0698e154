"""Workers that write their chunk's features to part GeoPackages, appended to the
output in SQLite (``batch_parts``, ``io.gpkg_append``): the output equals the
one-process layer feature for feature, R-tree and metadata included."""

from __future__ import annotations

import shutil
import sqlite3

import pyogrio
import pyproj
import pytest
import shapely

import citymesh_seg as cms
from citymesh_seg import batch
from citymesh_seg.batch_parts import Tally, finish_chunk, written
from citymesh_seg.cli import main
from citymesh_seg.io.gpkg_append import append_layer, same_layout
from citymesh_seg.io.vector_stream import _BatchedLayer, part_options, write_part

NRW = "citygml/nrw/LoD2_32_280_5657_1_NW.gml"
BERLIN = "citygml/berlin/berlin_open_data_sample_data.citygml"


@pytest.fixture(scope="module")
def nrw_results(data_dir):
    return [r for c in batch.run([str(data_dir / NRW)], batch.Job(method="planar")) for r in c.results]


def _layer(path, layer="segments"):
    return pyogrio.read_dataframe(path, layer=layer, fid_as_index=True)


def _same_layer(a, b, layer="segments") -> None:
    """Features (fids, attributes, geometry bytes) and the GeoPackage's own records of
    the layer equal; the file is sound for SQLite and its R-tree."""
    x, y = _layer(a, layer), _layer(b, layer)
    assert len(x) == len(y) > 0 and list(x.index) == list(y.index) == list(range(1, len(x) + 1))
    assert x.drop(columns="geometry").equals(y.drop(columns="geometry"))
    assert (shapely.to_wkb(x.geometry.values) == shapely.to_wkb(y.geometry.values)).all()
    rows = {}
    for p in (a, b):
        con = sqlite3.connect(p)
        try:
            assert con.execute("PRAGMA integrity_check").fetchone() == ("ok",)
            assert con.execute(f"SELECT rtreecheck('rtree_{layer}_geom')").fetchone() == ("ok",)
            rows[p] = (
                con.execute(f'SELECT fid, geom FROM "{layer}" ORDER BY fid').fetchall(),
                con.execute(f'SELECT * FROM "rtree_{layer}_geom" ORDER BY id').fetchall(),
                con.execute(
                    "SELECT min_x, min_y, max_x, max_y, srs_id FROM gpkg_contents WHERE table_name = ?", (layer,)
                ).fetchone(),
                con.execute("SELECT feature_count FROM gpkg_ogr_contents WHERE table_name = ?", (layer,)).fetchone(),
                sorted(con.execute("SELECT name, sql FROM sqlite_master WHERE type = 'trigger'").fetchall()),
                con.execute("SELECT * FROM gpkg_spatial_ref_sys ORDER BY srs_id").fetchall(),
            )
        finally:
            con.close()
    for i, what in enumerate(("geometry blobs", "R-tree", "extent", "feature count", "triggers")):
        assert rows[a][i] == rows[b][i], what
    # the CRS table: the same CRSs under the same ids (GDAL's WKT of a CRS can differ
    # in details between processes: the suite's own and a fresh worker)
    assert [r[:4] for r in rows[a][5]] == [r[:4] for r in rows[b][5]]
    for r, q in zip(rows[a][5], rows[b][5]):
        assert r[4] == q[4] or pyproj.CRS.from_wkt(r[4]).equals(pyproj.CRS.from_wkt(q[4]))
    assert rows[a][3] == (len(x),)
    # the R-tree answers a spatial filter as it does for the one-process file
    x0, y0, x1, y1 = x.geometry.iloc[len(x) // 2].bounds  # around a building in the middle
    box = (x0 - 20, y0 - 20, x1 + 20, y1 + 20)
    fa = pyogrio.read_dataframe(a, layer=layer, bbox=box, fid_as_index=True).index
    fb = pyogrio.read_dataframe(b, layer=layer, bbox=box, fid_as_index=True).index
    assert 0 < len(fa) < len(x) and sorted(fa) == sorted(fb)  # (in R-tree node order)


@pytest.mark.parametrize("level", ["segment", "face"])
def test_parts_appended_in_sqlite_equal_the_one_process_layer(nrw_results, tmp_path, level):
    """Three parts written as workers write them, appended by the output's writer:
    the same file content as the buildings written by one writer; GDAL then appends
    to it as to its own file (the R-tree triggers were made again)."""
    one = tmp_path / "one.gpkg"
    with cms.open_writer(str(one), level=level) as sink:
        sink.write(nrw_results)
    opts = part_options(tmp_path / "out.gpkg", level=level)
    cuts = [0, 30, 31, 113]  # a part of one building too
    parts = [
        write_part(nrw_results[a:b], tmp_path / f"p{i}.gpkg", opts) for i, (a, b) in enumerate(zip(cuts, cuts[1:]))
    ]
    assert [p.features for p in parts] and sum(p.features for p in parts) == len(_layer(one))
    out = tmp_path / "out.gpkg"
    with cms.open_writer(str(out), level=level) as sink:
        assert all(sink.append_part(p) for p in parts)
    _same_layer(str(one), str(out))
    # GDAL appends after the parts as after its own features: triggers and R-tree work
    extra = _layer(one).iloc[:5]
    for p in (one, out):
        pyogrio.write_dataframe(extra, p, layer="segments", append=True)
    _same_layer(str(one), str(out))


def test_buildings_and_parts_keep_their_order(nrw_results, tmp_path):
    """Buildings written by the parent (a chunk run again here) and parts appended in
    between come out in the order they were given."""
    one = tmp_path / "one.gpkg"
    cms.save(nrw_results, str(one))
    opts = part_options(tmp_path / "out.gpkg")
    p1 = write_part(nrw_results[20:60], tmp_path / "p1.gpkg", opts)
    out = tmp_path / "out.gpkg"
    with cms.open_writer(str(out)) as sink:
        sink.write(nrw_results[:20])
        assert sink.append_part(p1)
        sink.write(nrw_results[60:])
    _same_layer(str(one), str(out))


def test_a_part_in_another_crs_or_layout_is_refused(data_dir, nrw_results, tmp_path):
    """A part whose CRS is not the layer's is not appended (its chunk is then written
    by the parent, which reprojects); a layer with other columns is refused by
    ``append_layer`` and the target is left as it was."""
    out = tmp_path / "out.gpkg"
    wgs = write_part(nrw_results[:5], tmp_path / "wgs.gpkg", part_options(out, to_crs="EPSG:4326"))
    native = write_part(nrw_results[5:10], tmp_path / "native.gpkg", part_options(out))
    with cms.open_writer(str(out)) as sink:
        assert sink.append_part(native)
        assert not sink.append_part(wgs)
    assert len(_layer(out)) == native.features
    other = tmp_path / "attributes.gpkg"  # the input's attributes as further columns
    cms.save(nrw_results[:5], str(other), attributes=True)
    assert same_layout(out, native.path, "segments") and not same_layout(out, other, "segments")
    before = out.read_bytes()
    with pytest.raises(ValueError, match="other columns"):
        append_layer(out, other, "segments")
    assert out.read_bytes() == before


def test_no_parts_for_outputs_made_on_close_or_with_kept_layers(nrw_results, tmp_path):
    out = tmp_path / "out.gpkg"
    assert part_options(out, attributes=True) is None
    assert part_options(tmp_path / "out.gml") is None
    assert part_options(tmp_path / "out.fgb")["layer"] == "out"
    cms.save(nrw_results[:3], str(out), layer="other")
    assert part_options(out) is None  # its layer "other" is kept: the output starts as a copy of it
    assert part_options(out, layer="other") is not None


@pytest.mark.parametrize("suffix", [".gpkg", ".fgb", ".geojson"])
def test_cli_pool_parts_equal_jobs_1(data_dir, tmp_path, monkeypatch, suffix):
    """``--jobs 2`` over member ranges of two files in one CRS and one in another: the
    parts of the first two are appended (counted in the parent), the third is run
    again in the parent; the file equals the one-process file, and no part is left."""
    monkeypatch.setattr(batch, "CHUNK_BYTES", 400_000)
    monkeypatch.setattr(batch, "MIN_CHUNK_BYTES", 400_000)
    taken = []
    real = _BatchedLayer.append_part

    def counted(self, part):
        ok = real(self, part)
        taken.append(ok)
        return ok

    monkeypatch.setattr(_BatchedLayer, "append_part", counted)
    inputs = [str(data_dir / NRW), str(data_dir / NRW), str(data_dir / BERLIN)]
    out = {j: tmp_path / f"j{j}" / f"out{suffix}" for j in ("1", "2")}  # one name: the layer's
    for j in ("1", "2"):
        out[j].parent.mkdir()
        assert main(["segment", *inputs, "-o", str(out[j]), "--jobs", j, "--method", "planar"]) == 0
    n_berlin = len(batch.plan_chunks(inputs[2:], 2))  # its CRS (EPSG:25833) is not the layer's
    assert taken.count(True) >= 8 and taken.count(False) == n_berlin >= 1
    assert all([p.name for p in out[j].parent.iterdir()] == [out[j].name] for j in out)
    if suffix == ".gpkg":
        _same_layer(str(out["1"]), str(out["2"]))
    elif suffix == ".geojson":
        assert out["1"].read_bytes() == out["2"].read_bytes()
    else:
        a, b = (pyogrio.read_dataframe(out[j]) for j in ("1", "2"))
        assert len(a) > 1000 and a.drop(columns="geometry").equals(b.drop(columns="geometry"))
        assert (shapely.to_wkb(a.geometry.values) == shapely.to_wkb(b.geometry.values)).all()


def test_finish_chunk_writes_the_part_and_keeps_the_tally(data_dir, tmp_path):
    path = str(data_dir / NRW)
    out = tmp_path / "o.gpkg"
    job = batch.Job(method="planar", layer_level="segment", layer_part=part_options(out))
    (chunk,) = batch.plan_chunks([path], 1)
    res = batch.run_chunk(chunk, job)
    expect = Tally()
    for r in res.results:
        expect.add(r)
    done = finish_chunk(res, job, tmp_path)
    assert done.results == [] and done.part is not None and done.tally == expect
    assert expect.buildings == 113 and expect.faces == sum(r.mesh.n_faces for r in batch.run_chunk(chunk, job).results)
    assert set(expect.areas) >= {"RoofSurface", "WallSurface", "GroundSurface"}
    assert pyogrio.read_info(done.part.path)["features"] == done.part.features > 113
    # the parent: the tally, then the chunk's failures; the part is gone once appended
    with cms.open_writer(str(out)) as sink:
        items = list(written([done], sink, job))
    assert items == [expect] and not (tmp_path / "part-000000.gpkg").exists()
    assert len(_layer(out)) == done.part.features


def test_resume_keeps_the_parts_until_the_output_is_written(data_dir, tmp_path):
    """With --resume, a worker's part stays in OUT.parts beside its chunk's key: a run
    after an interruption appends it without running the chunk; a missing part file
    makes its chunk run again."""
    from citymesh_seg.resume import Parts

    src = tmp_path / "nrw.gml"
    shutil.copyfile(data_dir / NRW, src)
    out = tmp_path / "o.gpkg"
    job = batch.Job(method="planar", layer_level="segment", layer_part=part_options(out))
    parts = Parts(f"{out}.parts", job)
    kw = dict(jobs=2, chunk_bytes=400_000, parts_dir=f"{out}.parts", resume=parts)
    first = list(batch.run([str(src)], job, **kw))
    assert len(first) >= 4 and all(r.part is not None and r.results == [] for r in first)
    assert all((tmp_path / "o.gpkg.parts" / f"part-{r.chunk.index:06d}.gpkg").is_file() for r in first)
    (tmp_path / "o.gpkg.parts" / "part-000001.gpkg").unlink()
    chunks = batch.plan_chunks([str(src)], 2, 400_000)
    assert parts.load(chunks[0]) is not None and parts.load(chunks[1]) is None
    kinds = []
    with cms.open_writer(str(out)) as sink:
        for item in written(batch.run([str(src)], job, **kw), sink, job, keep_parts=True):
            kinds.append(type(item).__name__)
            if not isinstance(item, Tally):
                sink.write([item])  # chunk 1, run again (alone: in this process)
    assert kinds.count("Tally") == len(first) - 1 and "Segmentation" in kinds
    one = tmp_path / "one.gpkg"
    assert main(["segment", str(src), "-o", str(one), "--jobs", "1", "--method", "planar"]) == 0
    _same_layer(str(one), str(out))
    assert (tmp_path / "o.gpkg.parts" / "part-000000.gpkg").is_file()  # kept for --resume


def test_layouts_compare_crs_definitions_by_meaning(nrw_results, tmp_path):
    """A part whose CRS definition is another text of the same CRS can be appended (its
    geometry blobs name the same srs_id); one of another CRS under that id cannot."""
    opts = part_options(tmp_path / "out.gpkg")
    a = write_part(nrw_results[:3], tmp_path / "a.gpkg", opts)
    variants = {}
    for name, wkt in (("same", a.crs.to_wkt("WKT2_2019")), ("other", pyproj.CRS("EPSG:4326").to_wkt())):
        p = tmp_path / f"{name}.gpkg"
        write_part(nrw_results[3:6], p, opts)
        con = sqlite3.connect(p)
        with con:
            con.execute("UPDATE gpkg_spatial_ref_sys SET definition = ? WHERE srs_id >= 100000", (wkt,))
        con.close()
        variants[name] = p
    assert same_layout(a.path, variants["same"], "segments")
    assert not same_layout(a.path, variants["other"], "segments")
    assert append_layer(a.path, variants["same"], "segments") == len(_layer(variants["same"]))


def test_cli_pool_error_leaves_no_output_and_no_parts(data_dir, tmp_path, monkeypatch, capsys):
    """A run that fails in the parent after parts were appended (a building without CRS
    after georeferenced ones) leaves neither the output, its temporary file, nor the
    parts folder; the error names both buildings' files, as with one job."""
    monkeypatch.setattr(batch, "CHUNK_BYTES", 400_000)
    monkeypatch.setattr(batch, "MIN_CHUNK_BYTES", 400_000)
    no_crs = data_dir / "cityjson/citygml4j/lod2_buildings_as_CityJSON_features.jsonl"
    for j in ("1", "2"):
        out = tmp_path / j / "out.gpkg"
        out.parent.mkdir()
        assert main(["segment", str(data_dir / NRW), str(no_crs), "-o", str(out), "--jobs", j]) == 1
        err = capsys.readouterr().err
        assert "has no CRS" in err and no_crs.name in err and "LoD2_32_280_5657_1_NW.gml" in err
        assert list(out.parent.iterdir()) == []


def test_a_chunk_that_cannot_be_one_part_is_left_to_the_parent(data_dir, nrw_results, tmp_path, monkeypatch):
    """Buildings with and without a CRS in one chunk cannot share a part's layer: the
    worker leaves no file behind (batches were already written) and hands the
    buildings on (with their features made ahead), so that the parent reports them
    as a one-process run does."""
    from citymesh_seg.io import vector_stream

    monkeypatch.setattr(vector_stream, "BATCH_FACES", 20)
    no_crs = next(iter(cms.read(str(data_dir / "cityjson/citygml4j/lod2_buildings_as_CityJSON_features.jsonl"))))
    mixed = nrw_results[:3] + [cms.segment_mesh(no_crs, "planar")]
    out = tmp_path / "o.gpkg"
    job = batch.Job(method="planar", layer_level="segment", layer_part=part_options(out))
    chunk = batch.Chunk(str(data_dir / NRW), None, 1)
    parts = tmp_path / "parts"
    parts.mkdir()
    res = finish_chunk(batch.ChunkResult(chunk, results=list(mixed)), job, parts)
    assert res.part is None and res.results == mixed and list(parts.iterdir()) == []
    assert all(r.derived(("layer", "segment")) is not None for r in res.results)
