"""One interface for every reconstruction method, and the registry that names them.

A method (backend) turns a tree's capture (:class:`datr_tools.recon.capture.TreeCapture`: the
capture view and any trajectory frames) and its masked capture view into a :class:`Reconstruction`:
a point cloud (and a mesh where the method makes one) in the **camera frame of the capture
view**, metres. Sensor methods (``zed-single``, ``zed-planar``) are metric as they come; a
learned method whose scale is not trusted sets ``metric=False`` and the pipeline applies scale
retrieval (s = H_ZED / H_rec) in the tree frame.

Each backend module registers itself with :func:`register_method`, giving its frozen
configuration dataclass; :func:`reconstruct` looks a method up by name. The registry is
filled when :mod:`datr_tools.recon` is imported (one import per backend module there), so
the learned methods of MM-Recon plug in by adding their module to ``BACKEND_MODULES``.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from datr_tools.config import Config
from datr_tools.errors import DatrInputError

DEFAULT_METHOD = "mm-recon"
"""The reconstruction method of the pipeline and of :func:`reconstruct` when none is named."""


@dataclass(frozen=True)
class Reconstruction:
    """A reconstructed tree in the camera frame of the capture view.

    Attributes
    ----------
    points_m : ndarray, shape (N, 3), float64
        Reconstructed surface points; metres when ``metric`` (camera frame: x right, y down,
        z forward).
    method : str
        Registered name of the method that made it.
    metric : bool
        True when the points are already in metres (sensor methods); False asks the pipeline
        for scale retrieval against the ZED cloud.
    mesh_vertices_m : ndarray, shape (V, 3), optional
        Mesh vertices in the frame and units of ``points_m``; None when the method makes none.
    mesh_faces : ndarray, shape (F, 3), int, optional
        Triangle vertex indices.
    config : dict
        The method's configuration as used (saved next to every output).
    seconds : float
        Wall time of the reconstruction.
    samples_m : tuple of ndarray, shape (N_k, 3)
        A generative method's K > 1 samples, in the frame and units of ``points_m``
        (empty for one sample and for the sensor methods).
    point_spread_m : ndarray, shape (N,), optional
        Per point of ``points_m``, the spread over the samples (same units; 0 where a point was
        measured, not generated); None when the method does not measure it.
    observed : ndarray of bool, shape (N,), optional
        True for the points the camera measured, False for those the method generated near
        them (MM-Recon's completion); None: every point is a measurement (the sensor methods,
        and another tool's reconstruction, which the toolkit cannot tell apart).
    debug : dict
        Intermediate arrays of the method, filled only when asked (``debug=True``).
    """

    points_m: np.ndarray
    method: str
    metric: bool = True
    mesh_vertices_m: np.ndarray | None = None
    mesh_faces: np.ndarray | None = None
    config: dict = field(default_factory=dict)
    seconds: float = 0.0
    samples_m: tuple[np.ndarray, ...] = ()
    point_spread_m: np.ndarray | None = None
    observed: np.ndarray | None = None
    debug: dict = field(default_factory=dict)

    def __post_init__(self):
        points = np.array(self.points_m, dtype=np.float64)  # a copy: the caller's array is left writable
        if points.ndim != 2 or points.shape[1] != 3 or len(points) == 0:
            raise DatrInputError(f"{self.method} reconstruction is empty or not (N, 3): shape {points.shape}")
        if not np.all(np.isfinite(points)):
            raise DatrInputError(f"{self.method} reconstruction has non-finite points")
        points.setflags(write=False)
        object.__setattr__(self, "points_m", points)
        if (self.mesh_vertices_m is None) != (self.mesh_faces is None):
            raise DatrInputError(f"{self.method} reconstruction: mesh vertices and faces go together")
        if self.observed is not None:
            observed = np.array(self.observed, dtype=bool)
            if observed.shape != (len(points),):
                raise DatrInputError(f"{self.method} reconstruction: observed must have one flag per point")
            object.__setattr__(self, "observed", observed)
        if self.mesh_vertices_m is not None:
            object.__setattr__(self, "mesh_vertices_m", np.array(self.mesh_vertices_m, dtype=np.float64))
            object.__setattr__(self, "mesh_faces", np.array(self.mesh_faces, dtype=np.int64))

    @property
    def has_mesh(self) -> bool:
        return self.mesh_vertices_m is not None and self.mesh_faces is not None and len(self.mesh_faces) > 0


@dataclass(frozen=True)
class CrownOption(Config):
    """The option every method of the capture view shares: whether the pipeline infers the crown
    the frame cut off (:mod:`datr_tools.crown`) on top of the method's reconstruction.

    Attributes
    ----------
    infer_crown : bool
        False: only what was seen (observed and completed points; height and branch count then
        stay the measured lower bounds on a tree the frame cuts).
    """

    infer_crown: bool = True


ReconstructFunction = Callable[..., Reconstruction]


@dataclass(frozen=True)
class ReconstructionMethod:
    """A registered method: its name, function, configuration type and a one-line description.

    ``function(tree, masked, *, config, debug)`` returns a :class:`Reconstruction`; see
    :func:`reconstruct`.
    """

    name: str
    function: ReconstructFunction
    config_type: type[Config]
    description: str


_REGISTRY: dict[str, ReconstructionMethod] = {}


def register_method(
    name: str, *, config_type: type[Config], description: str
) -> Callable[[ReconstructFunction], ReconstructFunction]:
    """Decorator that registers a reconstruction function under ``name``.

    Parameters
    ----------
    name : str
        The method's name on the command line (``--method NAME``) and in the reports.
    config_type : type
        The frozen dataclass of its parameters, a :class:`datr_tools.config.Config`;
        ``config_type()`` must give the defaults.
    description : str
        One line for ``datr reconstruct --help`` and the README.
    """

    def decorator(function: ReconstructFunction) -> ReconstructFunction:
        if not (isinstance(config_type, type) and issubclass(config_type, Config)):
            raise TypeError(f"reconstruction method {name!r}: config_type must derive from datr_tools.config.Config")
        if name in _REGISTRY and _REGISTRY[name].function is not function:
            raise ValueError(f"reconstruction method {name!r} is registered twice")
        _REGISTRY[name] = ReconstructionMethod(name, function, config_type, description)
        return function

    return decorator


def available_methods() -> dict[str, ReconstructionMethod]:
    """The registered methods by name (import :mod:`datr_tools.recon` to fill the registry)."""
    import datr_tools.recon  # noqa: F401  (registers the built-in backends)

    return dict(_REGISTRY)


def get_method(name: str) -> ReconstructionMethod:
    methods = available_methods()
    if name not in methods:
        raise DatrInputError(f"unknown reconstruction method {name!r}; available: {', '.join(sorted(methods))}")
    return methods[name]


def reconstruct(
    tree, masked, *, method: str = DEFAULT_METHOD, config: Any = None, debug: bool = False
) -> Reconstruction:
    """Reconstruct one tree with a registered method.

    Parameters
    ----------
    tree : datr_tools.recon.capture.TreeCapture
        The tree's capture view, its id, and for multi-frame methods its trajectory frames.
    masked : datr_tools.mask.MaskedCapture
        The masked capture view (mask, masked RGB, colourised depth, partial cloud).
    method : str
        A name from :func:`available_methods`.
    config : dataclass, optional
        The method's configuration (its ``config_type``); defaults when None.
    debug : bool
        Keep the method's intermediate arrays in ``Reconstruction.debug``.

    Returns
    -------
    Reconstruction
        With ``method``, ``config`` (as a dict) and ``seconds`` filled in.
    """
    entry = get_method(method)
    config = entry.config_type() if config is None else config
    if not isinstance(config, entry.config_type):
        raise DatrInputError(f"method {method!r} takes a {entry.config_type.__name__}, got {type(config).__name__}")
    start = time.perf_counter()
    result = entry.function(tree, masked, config=config, debug=debug)
    return Reconstruction(
        points_m=result.points_m,
        method=method,
        metric=result.metric,
        mesh_vertices_m=result.mesh_vertices_m,
        mesh_faces=result.mesh_faces,
        config=config.to_dict(),
        seconds=time.perf_counter() - start,
        samples_m=result.samples_m,
        point_spread_m=result.point_spread_m,
        observed=result.observed,
        debug=result.debug if debug else {},
    )
