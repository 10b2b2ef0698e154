"""The edge table, dual graph, vertex graph and geodesic distances of ``features.py`` that the
sharp-vertex method uses (once its own copies): equal to the arrays the copies gave, exact on grids."""

from __future__ import annotations

import numpy as np

import citymesh_seg as cms
import citymesh_seg.features as features
from citymesh_seg.features import edge_face_incidence, face_adjacency
from citymesh_seg.segment.sharp_vertices import edge_table, face_pairs, geodesic_distances, vertex_graph
from tests.segment.shapes import grid


def _face_adjacency_by_rows(faces):
    """The dual graph as features.face_adjacency computed it before its 1-d keys: np.unique over rows."""
    edges, eoc = edge_face_incidence(faces)
    e_id, f_id = eoc.ravel(), np.repeat(np.arange(len(faces)), 3)
    order = np.argsort(e_id, kind="stable")
    e_s, f_s = e_id[order], f_id[order]
    starts = np.flatnonzero(np.r_[True, e_s[1:] != e_s[:-1]])
    counts = np.diff(np.r_[starts, len(e_s)])
    pa, pb, pe = [], [], []
    for k in np.unique(counts[counts >= 2]):
        st = starts[counts == k]
        blk = f_s[st[:, None] + np.arange(k)]
        i, j = np.triu_indices(k, 1)
        pa.append(blk[:, i].ravel())
        pb.append(blk[:, j].ravel())
        pe.append(np.repeat(e_s[st], len(i)))
    a, b, e = np.concatenate(pa), np.concatenate(pb), np.concatenate(pe)
    keep = a != b
    a, b, e = a[keep], b[keep], e[keep]
    pairs, idx = np.unique(np.stack([np.minimum(a, b), np.maximum(a, b)], axis=1), axis=0, return_index=True)
    return pairs, edges[e[idx]]


def test_edge_table_and_face_pairs_are_features(data_dir):
    """The sharp-vertex method uses features' edge table and dual graph (same arrays as its own
    copies had): the 1-d-key dual graph equals the row-unique one, on a closed mesh and on one
    with a non-manifold edge, a degenerate face, a duplicate face and two faces sharing two edges."""
    human = next(iter(cms.read(data_dir / "psb/off/1.off")))
    assert edge_table is edge_face_incidence
    e, c = edge_table(human.faces, human.n_vertices)
    for faces in (
        human.faces,
        np.array([[0, 1, 2], [1, 0, 3], [0, 1, 4], [2, 1, 2], [0, 1, 2], [5, 6, 7], [6, 5, 7], [7, 8, 9]]),
    ):
        p1, s1 = face_adjacency(faces)
        p0, s0 = _face_adjacency_by_rows(faces)
        np.testing.assert_array_equal(p1, p0)
        np.testing.assert_array_equal(s1, s0)
        p2, s2 = face_pairs(*edge_face_incidence(faces))
        np.testing.assert_array_equal(p2, p1)
        np.testing.assert_array_equal(s2, s1)
        for (fa, fb), edge in zip(p1, s1):  # the shared edge is an edge of both faces
            assert set(edge) <= set(faces[fa]) and set(edge) <= set(faces[fb])
    assert len(e) == 3 * human.n_faces // 2 and c.shape == (human.n_faces, 3)


def test_geodesic_distances_flat_grid():
    v, f, ij = grid(7, 5, h=0.5)
    g = vertex_graph(v, f)
    src = np.array([0, 17, len(v) - 1])
    D = geodesic_distances(g, src)
    for r, s in enumerate(src):
        di = ij[:, 0] - ij[s, 0]
        dj = ij[:, 1] - ij[s, 1]
        same = np.sign(di) * np.sign(dj) >= 0
        # along the diagonals where both steps have the same sign, else only axis steps
        exact = 0.5 * np.where(
            same, np.sqrt(2) * np.minimum(abs(di), abs(dj)) + abs(abs(di) - abs(dj)), abs(di) + abs(dj)
        )
        np.testing.assert_allclose(D[r], exact, rtol=1e-12, atol=1e-12)
    # targets subset, symmetric, small chunks give the same
    tg = np.array([3, 0, 40])
    sub = geodesic_distances(g, src, tg)
    np.testing.assert_allclose(sub, D[:, tg])
    old = features.DIJKSTRA_CHUNK_ELEMENTS
    try:
        features.DIJKSTRA_CHUNK_ELEMENTS = 1
        np.testing.assert_allclose(geodesic_distances(g, src), D)
    finally:
        features.DIJKSTRA_CHUNK_ELEMENTS = old


def test_geodesic_other_component_is_euclidean():
    v, f, _ = grid(2, 2, h=1.0)
    v2 = np.r_[v, v + [10, 0, 3]]
    f2 = np.r_[f, f + len(v)]
    g = vertex_graph(v2, f2)
    d = geodesic_distances(g, [0], None, v2)
    np.testing.assert_allclose(d[0, len(v)], np.hypot(10, 3))
    assert np.isinf(geodesic_distances(g, [0])[0, len(v)])
