"""Segmenter API (scikit-learn style), the method registry and the progress protocol.

A segmenter is a small class::

    @register("my-method")
    class MyMethod(Segmenter):
        def __init__(self, *, n_segments=5, random_state=None):   # keyword-only, stores only
            self.n_segments = n_segments
            self.random_state = random_state

        def _validate_params(self):            # called by fit()
            ...

        def _fit(self, mesh, progress):        # returns (m,) integer labels
            report(progress, 0.5, "half way")  # raises Cancelled if the caller says stop
            ...

``fit(mesh, progress=None)`` validates the parameters and the input, calls
``_fit`` and stores ``labels_ (m,) int64`` with contiguous values 0..n-1 (one
segment per face); ``fit_predict`` returns them. ``get_params`` / ``set_params``
introspect the ``__init__`` signature like scikit-learn's ``BaseEstimator``.

Progress: a callable ``progress(fraction: float, message: str) -> bool`` with
``fraction`` in [0, 1]; returning ``False`` (not merely a falsy ``None``) asks
the segmenter to stop, which it does by raising :class:`Cancelled`.
"""
from __future__ import annotations

import inspect
import logging
import numbers
from typing import Callable, ClassVar, Protocol, TypeVar

import numpy as np

from ..errors import CityMeshError
from ..mesh import BuildingMesh

logger = logging.getLogger(__name__)

__all__ = ["Segmenter", "Progress", "Cancelled", "report", "contiguous_labels", "check_count",
           "SEGMENTERS", "register", "get_segmenter", "available_methods"]


class Cancelled(CityMeshError):
    """The progress callback returned False: the segmentation was stopped."""


class Progress(Protocol):
    """``progress(fraction, message) -> bool``; ``False`` means cancel."""

    def __call__(self, fraction: float, message: str) -> bool | None: ...


def report(progress: Progress | None, fraction: float, message: str) -> None:
    """Call ``progress`` (if any) and raise :class:`Cancelled` when it returns False.

    ``fraction`` is clipped to [0, 1].
    """
    if progress is not None and progress(min(max(float(fraction), 0.0), 1.0), message) is False:
        raise Cancelled(f"cancelled: {message}")


def check_count(name: str, value, *, automatic: bool = False) -> None:
    """Raise ``ValueError`` unless ``value`` is an integer >= 1 (not a bool), or
    None when ``automatic`` (the segmenter then chooses it)."""
    if automatic and value is None:
        return
    if isinstance(value, bool) or not isinstance(value, numbers.Integral) or value < 1:
        alt = " or None (automatic)" if automatic else ""
        raise ValueError(f"{name} must be an integer >= 1{alt}, got {value!r}")


def contiguous_labels(labels: np.ndarray) -> np.ndarray:
    """Relabel to 0..n-1 keeping the order of the values: (m,) int64.

    The mapping is monotone, so labels that are already contiguous are unchanged
    and per-segment arrays sorted by label stay aligned.
    """
    lab = np.asarray(labels)
    if lab.ndim != 1 or (lab.size and not np.issubdtype(lab.dtype, np.integer)):
        raise ValueError(f"labels must be a 1-d integer array, got shape {lab.shape} dtype {lab.dtype}")
    lab = lab.astype(np.int64, copy=False)
    if lab.size == 0:
        return lab.copy()
    if lab.min() >= 0 and lab.max() < 4 * lab.size + 1024:       # cheap path, no sort
        present = np.bincount(lab) > 0
        if present.all():
            return lab.copy()
        return (np.cumsum(present) - 1)[lab]
    return np.unique(lab, return_inverse=True)[1].astype(np.int64).reshape(-1)


class Segmenter:
    """Base class: parameters in ``__init__``, work in ``fit``.

    Attributes set by ``fit``
    -------------------------
    labels_ : (m,) int64   segment of each face, values 0..n-1, all present
    n_segments_ : int      n, the number of distinct segments found
    """

    #: registry name, set by :func:`register`
    name: ClassVar[str] = ""
    #: kinds of input ``fit`` takes ("mesh"; point-cloud methods add "points")
    accepts: ClassVar[tuple[str, ...]] = ("mesh",)

    # --------------------------------------------------------------- params
    @classmethod
    def _get_param_names(cls) -> list[str]:
        init = cls.__init__
        if init is object.__init__:
            return []
        params = list(inspect.signature(init).parameters.values())[1:]   # drop self
        for p in params:
            if p.kind in (p.VAR_POSITIONAL, p.VAR_KEYWORD):
                raise TypeError(f"{cls.__name__}.__init__ must list its parameters explicitly "
                                f"(no *args / **kwargs), found {p}")
        return sorted(p.name for p in params)

    def get_params(self, deep: bool = True) -> dict:
        """The ``__init__`` parameters and their current values (``deep`` is accepted for sklearn)."""
        return {name: getattr(self, name) for name in self._get_param_names()}

    def set_params(self, **params) -> "Segmenter":
        """Set parameters by name; unknown names raise ValueError listing the valid ones."""
        valid = self._get_param_names()
        for key, value in params.items():
            if key not in valid:
                raise ValueError(f"invalid parameter {key!r} for {type(self).__name__}; "
                                 f"valid parameters: {', '.join(valid)}")
            setattr(self, key, value)
        return self

    def __repr__(self):
        sig = inspect.signature(type(self).__init__).parameters
        shown = []
        for name, value in self.get_params().items():
            default = sig[name].default
            try:
                same = value is default or bool(value == default)
            except Exception:   # e.g. arrays
                same = False
            if not same:
                shown.append(f"{name}={value!r}")
        return f"{type(self).__name__}({', '.join(shown)})"

    # ------------------------------------------------------------------ fit
    def fit(self, mesh: BuildingMesh, progress: Progress | None = None) -> "Segmenter":
        """Validate parameters and input, segment, set ``labels_``; returns self.

        Raises :class:`Cancelled` when ``progress`` returns False.
        """
        self._validate_params()
        self._check_input(mesh)
        labels = np.asarray(self._fit(mesh, progress))
        if labels.shape != (mesh.n_faces,):
            raise RuntimeError(f"{type(self).__name__}._fit returned labels of shape {labels.shape} "
                               f"for the {mesh.n_faces} faces of building {mesh.id}")
        self.labels_ = contiguous_labels(labels)
        self.n_segments_ = int(self.labels_.max()) + 1
        if progress is not None:            # done: a late "cancel" no longer matters
            progress(1.0, f"{self.name or type(self).__name__}: {self.n_segments_} segments")
        return self

    def fit_predict(self, mesh: BuildingMesh, progress: Progress | None = None) -> np.ndarray:
        """``fit(mesh, progress).labels_``: (m,) int64."""
        return self.fit(mesh, progress=progress).labels_

    # ------------------------------------------------------------- override
    def _validate_params(self) -> None:
        """Raise ValueError for bad parameter values (called by ``fit``)."""

    def _fit(self, mesh: BuildingMesh, progress: Progress | None) -> np.ndarray:
        """Return (m,) integer labels; subclasses implement this."""
        raise NotImplementedError(f"{type(self).__name__} does not implement _fit")

    # ---------------------------------------------------------------- input
    def _check_input(self, mesh) -> None:
        if isinstance(mesh, BuildingMesh):
            if "mesh" not in self.accepts:
                raise TypeError(f"{type(self).__name__} does not take meshes; it accepts {self.accepts}")
            self._check_mesh(mesh)
            return
        raise TypeError(f"{type(self).__name__}.fit takes {' or '.join(self.accepts)} input "
                        f"(BuildingMesh), got {type(mesh).__name__}")

    @staticmethod
    def _check_mesh(mesh: BuildingMesh) -> None:
        """ValueError naming the building when it has no faces."""
        if mesh.n_faces == 0:
            raise ValueError(f"building {mesh.id} has no faces; there is nothing to segment "
                             f"(check the reader's skipped polygons: {len(mesh.skipped)} skipped)")


# ---------------------------------------------------------------- registry
#: method name -> Segmenter subclass
SEGMENTERS: dict[str, type[Segmenter]] = {}

S = TypeVar("S", bound=type)


def register(name: str) -> Callable[[S], S]:
    """Class decorator: make a Segmenter subclass available as ``name``."""
    def deco(cls):
        if not (isinstance(cls, type) and issubclass(cls, Segmenter)):
            raise TypeError(f"@register({name!r}) needs a Segmenter subclass, got {cls!r}")
        other = SEGMENTERS.get(name)
        if other is not None and other.__qualname__ != cls.__qualname__:
            raise ValueError(f"segmentation method {name!r} is already registered by {other.__module__}.{other.__qualname__}")
        cls.name = name
        SEGMENTERS[name] = cls
        return cls
    return deco


def available_methods() -> tuple[str, ...]:
    """Registered method names, sorted."""
    return tuple(sorted(SEGMENTERS))


def get_segmenter(name: str, **params) -> Segmenter:
    """An instance of the method registered as ``name`` with these parameters.

    Raises ValueError naming the known methods when ``name`` is unknown, and the
    method's parameters when a parameter is unknown.
    """
    cls = SEGMENTERS.get(name)
    if cls is None:
        raise ValueError(f"unknown segmentation method {name!r}; known methods: "
                         f"{', '.join(available_methods()) or '(none registered)'}")
    unknown = sorted(set(params) - set(cls._get_param_names()))
    if unknown:
        raise ValueError(f"method {name!r} has no parameter {', '.join(map(repr, unknown))}; "
                         f"its parameters: {', '.join(cls._get_param_names())}")
    return cls(**params)
