"""Segmenter API (scikit-learn style) and the progress protocol (the method registry: ``registry``).

A segmenter is a small class::

    @register("my-method")
    class MyMethod(Segmenter):
        parameters = {"n_segments": Int(1), "random_state": Seed()}   # each __init__ parameter, once

        def __init__(self, *, n_segments=5, random_state=None):   # keyword-only, stores only
            self.n_segments = n_segments
            self.random_state = random_state

        def _fit(self, mesh, progress):        # returns (m,) integer labels
            report(progress, 0.5, "half way")  # raises Cancelled if the caller says stop
            ...

``parameters`` declares every ``__init__`` parameter once (type, range or
choices); :func:`check_params` checks them all against it, with one message
style (``ValueError`` naming the parameter and its allowed values), when
``_validate_params()`` runs: in ``fit`` and, before any file is read, in
``pipeline.make_segmenter`` (once per class and parameter values of plain types:
``_validate_once``). A subclass overrides ``_validate_params`` only for
rules between parameters (calling ``super()._validate_params()`` first).

``fit(mesh, progress=None)`` validates the parameters and the input, calls
``_fit`` and stores ``labels_ (m,) int64`` with contiguous values 0..n-1 (one
segment per face); ``fit_predict`` returns them. ``get_params`` / ``set_params``
introspect the ``__init__`` signature like scikit-learn's ``BaseEstimator``.

Progress: a callable ``progress(fraction: float, message: str) -> bool`` with
``fraction`` in [0, 1]; returning ``False`` (not merely a falsy ``None``) asks
the segmenter to stop, which it does by raising :class:`Cancelled`.
"""

from __future__ import annotations

import functools
import inspect
import logging
import math
import numbers
from collections.abc import Callable
from typing import ClassVar, Protocol

import numpy as np

from ..errors import CityMeshError
from ..figures import contiguous_labels  # noqa: F401  (segmenters and tests take it from here)
from ..mesh import BuildingMesh

# the registry has its own module (listing the methods imports none of them); its names stay importable from here
from .registry import SEGMENTERS, available_methods, get_segmenter, register  # noqa: F401

logger = logging.getLogger(__name__)

__all__ = [
    "Segmenter",
    "Progress",
    "Cancelled",
    "report",
    "reporter",
    "contiguous_labels",
    "check_count",
    "Param",
    "Int",
    "Real",
    "Choice",
    "Bool",
    "Seed",
    "check_params",
    "SEGMENTERS",
    "register",
    "get_segmenter",
    "available_methods",
]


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


def reporter(progress: Progress | None) -> Callable[[float, str], None] | None:
    """:func:`report` bound to ``progress``, for helpers that take a plain
    ``callback(fraction, message)`` (``features.geodesic_distances``); None without progress."""
    return None if progress is None else functools.partial(report, progress)


# ------------------------------------------------------------- parameters
class Param:
    """The declared type and allowed values of one parameter (see :class:`Int`, :class:`Real`,
    :class:`Choice`, :class:`Bool`, :class:`Seed`).

    ``none``: what None means where None is allowed (e.g. ``"automatic"``), else None.
    """

    none: str | None = None

    def accepts(self, value) -> bool:
        """True when ``value`` is allowed."""
        raise NotImplementedError

    def allowed(self) -> str:
        """The allowed values in words, e.g. ``"an integer >= 1 or None (automatic)"``."""
        raise NotImplementedError

    def _or_none(self, text: str) -> str:
        return text if self.none is None else f"{text} or None ({self.none})"

    def message(self, name: str, value) -> str:
        return f"{name} must be {self.allowed()}, got {value!r}"

    def check(self, name: str, value) -> None:
        """Raise ``ValueError`` naming ``name`` and the allowed values unless ``value`` is allowed."""
        if not (self.none is not None if value is None else self.accepts(value)):
            raise ValueError(self.message(name, value))

    def __repr__(self):
        return f"{type(self).__name__}({', '.join(f'{k}={v!r}' for k, v in vars(self).items())})"


def _bounds(low, high, low_open: bool, high_open: bool) -> str:
    if low is not None and high is not None:
        return f"in {'(' if low_open else '['}{low:g}, {high:g}{')' if high_open else ']'}"
    if low is not None:
        return f"{'>' if low_open else '>='} {low:g}"
    return f"{'<' if high_open else '<='} {high:g}" if high is not None else ""


def _within(v, low, high, low_open: bool, high_open: bool) -> bool:
    return (low is None or (v > low if low_open else v >= low)) and (
        high is None or (v < high if high_open else v <= high)
    )


class Int(Param):
    """An integer (not a bool) in [low, high] (None: unbounded)."""

    def __init__(self, low: int | None = None, high: int | None = None, *, none: str | None = None):
        self.low, self.high, self.none = low, high, none

    def accepts(self, value) -> bool:
        return (
            isinstance(value, numbers.Integral)
            and not isinstance(value, (bool, np.bool_))
            and _within(value, self.low, self.high, False, False)
        )

    def allowed(self) -> str:
        return self._or_none(" ".join(filter(None, ["an integer", _bounds(self.low, self.high, False, False)])))


class Real(Param):
    """A real number (not a bool, never NaN; finite unless ``finite=False``) within the bounds;
    ``unit`` is named after the range (e.g. ``"degrees"``)."""

    def __init__(
        self,
        low: float | None = None,
        high: float | None = None,
        *,
        low_open: bool = False,
        high_open: bool = False,
        finite: bool = True,
        unit: str = "",
        none: str | None = None,
    ):
        self.low, self.high, self.low_open, self.high_open = low, high, low_open, high_open
        self.finite, self.unit, self.none = finite, unit, none

    def accepts(self, value) -> bool:
        if not isinstance(value, numbers.Real) or isinstance(value, (bool, np.bool_)):
            return False
        try:
            v = float(value)
        except OverflowError:  # an int beyond float's range
            return False
        return (
            v == v
            and (math.isfinite(v) or not self.finite)
            and _within(v, self.low, self.high, self.low_open, self.high_open)
        )

    def allowed(self) -> str:
        bounded = self.low is not None and self.high is not None
        kind = "a finite number" if self.finite and not bounded else "a number"
        text = " ".join(filter(None, [kind, _bounds(self.low, self.high, self.low_open, self.high_open)]))
        return self._or_none(f"{text} ({self.unit})" if self.unit else text)


class Choice(Param):
    """One of the given strings."""

    def __init__(self, *choices: str, none: str | None = None):
        self.choices, self.none = tuple(choices), none

    def accepts(self, value) -> bool:
        return isinstance(value, str) and value in self.choices

    def allowed(self) -> str:
        return self._or_none(f"one of {', '.join(map(repr, self.choices))}")

    def message(self, name: str, value) -> str:
        return f"{name}={value!r} is not {self.allowed()}"


class Bool(Param):
    """True or False (numpy's bool too)."""

    def accepts(self, value) -> bool:
        return isinstance(value, (bool, np.bool_))

    def allowed(self) -> str:
        return "True or False"


class Seed(Param):
    """A ``random_state``: None, an int >= 0 or a numpy Generator."""

    none = "fresh randomness"

    def accepts(self, value) -> bool:
        return isinstance(value, np.random.Generator) or Int(0).accepts(value)

    def allowed(self) -> str:
        return "None, an int >= 0 or a numpy Generator"


#: (segmenter class, parameters) that ``_validate_params`` accepted (``_validate_once``)
_ACCEPTED: set = set()
_PLAIN = (type(None), bool, int, float, str)


def _params_key(cls, params: dict):
    """A hashable key of plain parameter values, or None (an array, a Generator, ...)."""

    def plain(v):
        return type(v) in _PLAIN or (type(v) is tuple and all(plain(x) for x in v))

    if not all(plain(v) for v in params.values()):
        return None
    return cls, tuple(sorted((k, type(v), v) for k, v in params.items()))


def check_params(params: dict, declared: dict[str, Param]) -> None:
    """Check every declared parameter: ``ValueError`` naming the first refused one and its allowed values.

    ``params`` : name -> value (``Segmenter.get_params()``); ``declared`` : name -> :class:`Param`
    (``Segmenter.parameters``). Names without a declaration are not checked here
    (:func:`register` refuses a class that leaves one out).
    """
    for name, spec in declared.items():
        if name in params:
            spec.check(name, params[name])


def check_count(name: str, value, *, automatic: bool = False) -> None:
    """Raise ``ValueError`` unless ``value`` is an integer >= 1 (not a bool), or
    None when ``automatic`` (the segmenter then chooses it)."""
    if type(value) is int and value >= 1:  # the common case, without the ABC check (per building)
        return
    Int(1, none="automatic" if automatic else None).check(name, value)


@functools.cache
def _init_param_names(init, cls_name: str) -> tuple[str, ...]:
    """Sorted parameter names of an ``__init__`` (``TypeError`` for ``*args`` / ``**kwargs``)."""
    if init is object.__init__:
        return ()
    params = list(inspect.signature(init).parameters.values())[1:]  # drop self
    for p in params:
        if p.kind in (p.VAR_POSITIONAL, p.VAR_KEYWORD):
            raise TypeError(f"{cls_name}.__init__ must list its parameters explicitly (no *args / **kwargs), found {p}")
    return tuple(sorted(p.name for p in params))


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
    #: name -> :class:`Param`, one for every ``__init__`` parameter
    parameters: ClassVar[dict[str, Param]] = {}

    # --------------------------------------------------------------- params
    @classmethod
    def _get_param_names(cls) -> list[str]:
        """The ``__init__`` parameter names, sorted (a new list per call; the signature
        is inspected once per class: ``inspect.signature`` cost 0.3 s per 900 buildings)."""
        return list(_init_param_names(cls.__init__, cls.__name__))

    def get_params(self, deep: bool = True) -> dict:
        """The ``__init__`` parameters and their current values (``deep`` is accepted for sklearn)."""
        return {name: getattr(self, name) for name in self._get_param_names()}

    def set_params(self, **params) -> Segmenter:
        """Set parameters by name; unknown names raise ValueError listing the valid ones."""
        valid = self._get_param_names()
        for key, value in params.items():
            if key not in valid:
                raise ValueError(
                    f"invalid parameter {key!r} for {type(self).__name__}; valid parameters: {', '.join(valid)}"
                )
            setattr(self, key, value)
        return self

    def __repr__(self):
        sig = inspect.signature(type(self).__init__).parameters
        shown = []
        for name, value in self.get_params().items():
            default = sig[name].default
            try:
                same = value is default or bool(value == default)
            except Exception:  # e.g. arrays
                same = False
            if not same:
                shown.append(f"{name}={value!r}")
        return f"{type(self).__name__}({', '.join(shown)})"

    # ------------------------------------------------------------------ fit
    def fit(self, mesh: BuildingMesh, progress: Progress | None = None) -> Segmenter:
        """Validate parameters and input, segment, set ``labels_``; returns self.

        Raises :class:`Cancelled` when ``progress`` returns False.
        """
        self._validate_once()
        self._check_input(mesh)
        labels = np.asarray(self._fit(mesh, progress))
        if labels.shape != (mesh.n_faces,):
            raise RuntimeError(
                f"{type(self).__name__}._fit returned labels of shape {labels.shape} "
                f"for the {mesh.n_faces} faces of building {mesh.id}"
            )
        self.labels_ = contiguous_labels(labels)
        self.n_segments_ = int(self.labels_.max()) + 1
        if progress is not None:  # done: a late "cancel" no longer matters
            progress(1.0, f"{self.name or type(self).__name__}: {self.n_segments_} segments")
        return self

    def fit_predict(self, mesh: BuildingMesh, progress: Progress | None = None) -> np.ndarray:
        """``fit(mesh, progress).labels_``: (m,) int64."""
        return self.fit(mesh, progress=progress).labels_

    # ------------------------------------------------------------- override
    def _validate_params(self) -> None:
        """Raise ValueError for bad parameter values (called by ``fit`` and ``pipeline.make_segmenter``).

        Checks ``parameters`` (:func:`check_params`); overrides add the rules
        between parameters after ``super()._validate_params()``.
        """
        check_params(self.get_params(), self.parameters)

    def _validate_once(self) -> None:
        """``_validate_params``, skipped for parameters this class has accepted before
        (a run makes and fits a segmenter per building with the same parameters; the
        checks cost as much as segmenting a small building). Only parameters of plain
        values (numbers, strings, None, tuples of them) are remembered."""
        key = _params_key(type(self), self.get_params())
        if key is not None and key in _ACCEPTED:
            return
        self._validate_params()
        if key is not None:
            if len(_ACCEPTED) >= 4096:
                _ACCEPTED.clear()
            _ACCEPTED.add(key)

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
        raise TypeError(
            f"{type(self).__name__}.fit takes {' or '.join(self.accepts)} input "
            f"(BuildingMesh), got {type(mesh).__name__}"
        )

    @staticmethod
    def _check_mesh(mesh: BuildingMesh) -> None:
        """ValueError naming the building when it has no faces."""
        if mesh.n_faces == 0:
            raise ValueError(
                f"building {mesh.id} has no faces; there is nothing to segment "
                f"(check the reader's skipped polygons: {len(mesh.skipped)} skipped)"
            )
