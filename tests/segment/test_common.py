"""The segmenter contract, checked on every registered method (scikit-learn's
``parametrize_with_checks`` in spirit): registering a method adds it here.

Parameters declared once and checked before ``fit``; ``__init__`` stores only;
get/set_params, clone and pickling; ``fit`` returns self with labels
``(m,) int64`` numbered 0..k-1; determinism; progress and cancel; a
one-triangle, a two-component and an empty mesh.
"""

from __future__ import annotations

import inspect
import pickle

import numpy as np
import pytest

from citymesh_seg import BuildingMesh
from citymesh_seg.pipeline import make_segmenter
from citymesh_seg.segment import SEGMENTERS, Cancelled, available_methods
from citymesh_seg.segment.base import Bool, Choice, Int, Param, Real, Seed
from tests.segment.shapes import block, mesh_from_quads, voxel_quads

METHODS = available_methods()


def l_quads(offset=(0.0, 0.0, 0.0)) -> np.ndarray:
    """Outward quads of an L-shaped block of 3 × 2 × 2 unit voxels without one corner."""
    return voxel_quads(block(3, 2, 2, minus={(2, 1, 1)})) + np.asarray(offset)


def l_block() -> BuildingMesh:
    return mesh_from_quads(l_quads(), "l-block")


def two_blocks() -> BuildingMesh:
    return mesh_from_quads(np.concatenate([l_quads(), l_quads((10.0, 0.0, 0.0))]), "two-blocks")


def one_triangle() -> BuildingMesh:
    return BuildingMesh("one-triangle", np.array([[0.0, 0, 0], [1, 0, 0], [0, 1, 0]]), np.array([[0, 1, 2]]))


def assert_valid_labels(seg, mesh):
    lab = seg.labels_
    assert isinstance(lab, np.ndarray) and lab.shape == (mesh.n_faces,) and lab.dtype == np.int64
    assert lab.flags.c_contiguous
    np.testing.assert_array_equal(np.unique(lab), np.arange(lab.max() + 1))  # 0..k-1, all present
    assert seg.n_segments_ == lab.max() + 1


def bad_values(spec: Param) -> list:
    """Values the declaration ``spec`` refuses (a few of each kind, at its bounds)."""
    out = [object(), float("nan"), [1]]
    if spec.none is None:
        out.append(None)
    if isinstance(spec, Int):
        out += (
            [2.5, True, "3"]
            + ([spec.low - 1] if spec.low is not None else [])
            + ([spec.high + 1] if spec.high is not None else [])
        )
    elif isinstance(spec, Real):
        out += [True, "1"]
        if spec.low is not None:
            out.append(spec.low if spec.low_open else spec.low - 1)
        if spec.high is not None:
            out.append(spec.high if spec.high_open else spec.high + 1)
        if spec.finite:
            out.append(float("inf"))
    elif isinstance(spec, Choice):
        out += [spec.choices[0].upper() + "?", 1, True]
    elif isinstance(spec, Bool):
        out += [1, "yes"]
    elif isinstance(spec, Seed):
        out += [-1, 1.5, "seed", True]
    return out


def cls_of(method):
    return SEGMENTERS[method]


def fitted_kwargs(method) -> dict:
    """Defaults, with a fixed random_state where the method has one."""
    return {"random_state": 0} if "random_state" in cls_of(method).parameters else {}


# ------------------------------------------------------------------ parameters
@pytest.mark.parametrize("method", METHODS)
def test_parameters_declared_once(method):
    cls = cls_of(method)
    sig = inspect.signature(cls.__init__).parameters
    assert set(cls.parameters) == set(cls._get_param_names())
    assert all(isinstance(p, Param) for p in cls.parameters.values())
    assert all(p.kind is p.KEYWORD_ONLY for name, p in sig.items() if name != "self")
    cls()._validate_params()  # the defaults are allowed
    for name, spec in cls.parameters.items():
        default = sig[name].default
        assert (default is None and spec.none is not None) or spec.accepts(default), (name, default)


@pytest.mark.parametrize("method", METHODS)
def test_init_stores_only(method):
    cls = cls_of(method)
    seg = cls()
    assert vars(seg) == seg.get_params()  # no derived attributes
    for name, spec in cls.parameters.items():
        for bad in bad_values(spec):
            s = cls(**{name: bad})  # no validation in __init__
            assert getattr(s, name) is bad and vars(s).keys() == seg.get_params().keys()


@pytest.mark.parametrize("method", METHODS)
def test_bad_parameters_fail_before_fit(method):
    """Each refused value gives ValueError naming the parameter (and its allowed values)
    in _validate_params, which make_segmenter calls before any file is read."""
    cls = cls_of(method)
    for name, spec in cls.parameters.items():
        for bad in bad_values(spec):
            with pytest.raises(ValueError, match=rf"\b{name}\b") as err:
                cls(**{name: bad})._validate_params()
            assert spec.allowed() in str(err.value), (name, bad, str(err.value))
            with pytest.raises(ValueError, match=rf"\b{name}\b"):
                make_segmenter(method, **{name: bad})
    mesh = l_block()
    name, spec = next(iter(cls.parameters.items()))
    with pytest.raises(ValueError, match=rf"\b{name}\b"):
        cls(**{name: bad_values(spec)[0]}).fit(mesh)  # fit validates too


def test_sharp_vertex_weight_none_is_a_value_error():
    """The case of the issue: w1=None stopped a whole run with a TypeError at fit time."""
    with pytest.raises(ValueError, match=r"w1 must be a finite number >= 0, got None"):
        make_segmenter("sharp-vertex", w1=None)


@pytest.mark.parametrize("method", METHODS)
def test_get_set_params_round_trip_and_clone(method):
    cls = cls_of(method)
    seg = cls(**fitted_kwargs(method))
    params = seg.get_params()
    assert cls(**params).get_params() == params
    assert seg.set_params(**params) is seg and seg.get_params() == params
    with pytest.raises(ValueError, match="invalid parameter"):
        seg.set_params(no_such_parameter=1)
    sk = pytest.importorskip("sklearn.base")
    mesh = l_block()
    seg.fit(mesh)
    twin = sk.clone(seg)
    assert type(twin) is cls and twin is not seg and twin.get_params() == params
    assert not hasattr(twin, "labels_")  # a clone is unfitted
    np.testing.assert_array_equal(twin.fit(mesh).labels_, seg.labels_)


# ------------------------------------------------------------------------- fit
@pytest.mark.parametrize("method", METHODS)
def test_fit_returns_self_with_valid_labels(method):
    mesh = l_block()
    seg = cls_of(method)(**fitted_kwargs(method))
    assert seg.fit(mesh) is seg
    assert_valid_labels(seg, mesh)
    np.testing.assert_array_equal(cls_of(method)(**fitted_kwargs(method)).fit_predict(mesh), seg.labels_)


@pytest.mark.parametrize("method", METHODS)
def test_deterministic(method):
    mesh = l_block()
    cls = cls_of(method)
    a = cls(**fitted_kwargs(method)).fit(mesh).labels_
    b = cls(**fitted_kwargs(method)).fit(mesh).labels_
    np.testing.assert_array_equal(a, b)
    if "random_state" in cls.parameters:  # a seed or a Generator seeded alike
        g1 = cls(random_state=np.random.default_rng(7)).fit(mesh).labels_
        g2 = cls(random_state=np.random.default_rng(7)).fit(mesh).labels_
        np.testing.assert_array_equal(g1, g2)


@pytest.mark.parametrize("method", METHODS)
def test_pickle_unfitted_and_fitted(method):
    mesh = l_block()
    seg = cls_of(method)(**fitted_kwargs(method))
    again = pickle.loads(pickle.dumps(seg))
    assert type(again) is type(seg) and again.get_params() == seg.get_params()
    seg.fit(mesh)
    back = pickle.loads(pickle.dumps(seg))
    np.testing.assert_array_equal(back.labels_, seg.labels_)
    assert back.n_segments_ == seg.n_segments_
    np.testing.assert_array_equal(again.fit(mesh).labels_, seg.labels_)


@pytest.mark.parametrize("method", METHODS)
def test_progress_reaches_one_and_cancel_raises(method):
    mesh = l_block()
    calls = []
    seg = cls_of(method)(**fitted_kwargs(method))
    seg.fit(mesh, progress=lambda f, msg: calls.append((f, msg)))
    fr = [f for f, _ in calls]
    assert all(isinstance(m, str) for _, m in calls)
    assert fr and all(0.0 <= f <= 1.0 for f in fr) and fr == sorted(fr) and fr[-1] == 1.0
    for stop_at in (0, len(calls) // 2):  # at once, and half way
        n = [0]

        def cancel(f, msg, stop_at=stop_at, n=n):
            n[0] += 1
            return n[0] <= stop_at

        fresh = cls_of(method)(**fitted_kwargs(method))
        with pytest.raises(Cancelled):
            fresh.fit(mesh, progress=cancel)
        assert not hasattr(fresh, "labels_")


# ---------------------------------------------------------------- small meshes
@pytest.mark.parametrize("method", METHODS)
def test_one_triangle(method):
    """One face: one segment, or, where the method's K is larger than the faces, the
    package's ValueError naming the building (and K = 1 then works)."""
    mesh = one_triangle()
    cls = cls_of(method)
    k = cls().get_params().get("n_segments")
    if isinstance(k, int) and k > 1:
        with pytest.raises(ValueError, match=f"n_segments={k} exceeds the 1 faces of building one-triangle"):
            cls(**fitted_kwargs(method)).fit(mesh)
        seg = cls(n_segments=1, **fitted_kwargs(method)).fit(mesh)
    else:
        seg = cls(**fitted_kwargs(method)).fit(mesh)
    assert_valid_labels(seg, mesh)
    np.testing.assert_array_equal(seg.labels_, [0])


@pytest.mark.parametrize("method", METHODS)
def test_two_components(method):
    mesh = two_blocks()
    seg = cls_of(method)(**fitted_kwargs(method)).fit(mesh)
    assert_valid_labels(seg, mesh)
    assert seg.n_segments_ >= 2


@pytest.mark.parametrize("method", METHODS)
def test_empty_mesh_and_wrong_input(method):
    empty = BuildingMesh("empty-1", np.zeros((0, 3)), np.zeros((0, 3), np.int64))
    with pytest.raises(ValueError, match="building empty-1 has no faces"):
        cls_of(method)().fit(empty)
    with pytest.raises(TypeError, match="BuildingMesh"):
        cls_of(method)().fit(np.zeros((4, 3)))
