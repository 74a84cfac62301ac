"""Occlusion rays over one API and several backends, chosen by availability.

``embreex`` (Intel Embree 4, default), ``open3d`` (``RaycastingScene``, the
``open3d`` extra) and ``triangle`` (trimesh's pure-numpy engine, slow, for
reference). Each tracer answers one question: does a ray from an origin along
a direction hit any triangle?
"""

from __future__ import annotations

import functools
import itertools
import os
from collections.abc import Callable
from concurrent.futures import ThreadPoolExecutor

import numpy as np
import trimesh
from numpy.typing import NDArray

from lusee_geom.errors import InputError

__all__ = ["BACKENDS", "default_backend", "make_occlusion_tracer"]

BACKENDS = ("embreex", "open3d", "triangle")

#: Rays per chunk handed to one thread.
CHUNK_RAYS = 1 << 15

OcclusionTracer = Callable[[NDArray[np.float32], NDArray[np.float32]], NDArray[np.bool_]]


@functools.cache
def default_backend() -> str:
    """The first available backend of :data:`BACKENDS` (embreex when it imports:
    the others are then not imported at all, open3d alone takes 0.6 s)."""
    try:
        import embreex.rtcore_scene  # noqa: F401

        return "embreex"
    except Exception:
        pass
    from lusee_geom.backends import ray_backends

    for b in ray_backends():
        if b.available:
            return b.name
    return "triangle"


#: Acceleration structures kept between calls, most recent last: (mesh, backend, fn).
#: A few, since one BVH of a million triangles takes about 1 s and 100 MB.
_BUILT: list[tuple[trimesh.Trimesh, str, Callable]] = []
_BUILT_MAX = 2


def _built(mesh: trimesh.Trimesh, name: str) -> Callable:
    """The backend's occlusion function on ``mesh``, built once per mesh object
    (the shading paths call the tracer factory on every call with the same
    scene mesh; meshes are not modified after a scene is made)."""
    for i, (m, n, fn) in enumerate(_BUILT):
        if m is mesh and n == name:
            _BUILT.append(_BUILT.pop(i))
            return fn
    fn = {"embreex": _embreex, "open3d": _open3d, "triangle": _triangle}[name](mesh)
    _BUILT.append((mesh, name, fn))
    del _BUILT[:-_BUILT_MAX]
    return fn


def _threads(threads: int | None) -> int:
    return max(1, int(threads) if threads else (os.cpu_count() or 1))


@functools.cache
def _pool(threads: int) -> ThreadPoolExecutor:
    """One shared pool per thread count (many small tracer calls would otherwise
    pay for starting threads each time)."""
    return ThreadPoolExecutor(max_workers=threads, thread_name_prefix="lusee-rays")


def _submit(fn, origins, dirs, threads: int) -> Callable[[], NDArray[np.bool_]]:
    """Start ``fn`` on ``CHUNK_RAYS``-ray chunks in the shared pool; the returned
    function waits for them and gives the ``(n,) bool`` answers. One thread (or
    one chunk) runs at once, in the caller."""
    n = len(origins)
    if threads == 1 or n <= CHUNK_RAYS:
        out = fn(origins, dirs)
        return lambda: out
    bounds = [*range(0, n, CHUNK_RAYS), n]
    pool = _pool(threads)
    futures = [
        (a, b, pool.submit(fn, origins[a:b], dirs[a:b])) for a, b in itertools.pairwise(bounds)
    ]

    def result() -> NDArray[np.bool_]:
        out = np.empty(n, dtype=bool)
        for a, b, f in futures:
            out[a:b] = f.result()
        return out

    return result


class _Tracer:
    """``occluded(origins, directions) -> (n,) bool``; ``submit(origins,
    directions)`` starts the same call and returns a function that waits for its
    answers, so that the caller can work while the pool's threads trace (the
    arrays must not change until then)."""

    def __init__(self, fn: Callable, threads: int) -> None:
        self._fn, self._threads = fn, threads

    def submit(
        self, origins: NDArray[np.float32], dirs: NDArray[np.float32]
    ) -> Callable[[], NDArray[np.bool_]]:
        return _submit(self._fn, origins, dirs, self._threads)

    def __call__(self, origins: NDArray[np.float32], dirs: NDArray[np.float32]):
        return self.submit(origins, dirs)()


def _embreex(mesh: trimesh.Trimesh):
    from embreex import rtcore_scene
    from embreex.mesh_construction import TriangleMesh

    scene = rtcore_scene.EmbreeScene()
    TriangleMesh(
        scene,
        np.ascontiguousarray(mesh.vertices, dtype=np.float32),
        np.ascontiguousarray(mesh.faces, dtype=np.int32),
    )

    def occluded(origins, dirs):
        res = scene.run(
            np.ascontiguousarray(origins, dtype=np.float32),
            np.ascontiguousarray(dirs, dtype=np.float32),
            query="OCCLUDED",
        )
        return np.asarray(res) != -1  # embreex: 0 occluded, -1 free

    return occluded


def _open3d(mesh: trimesh.Trimesh):
    import open3d as o3d

    scene = o3d.t.geometry.RaycastingScene()
    scene.add_triangles(
        o3d.core.Tensor(np.asarray(mesh.vertices, dtype=np.float32)),
        o3d.core.Tensor(np.asarray(mesh.faces, dtype=np.uint32)),
    )

    def occluded(origins, dirs):
        rays = np.concatenate([origins, dirs], axis=1).astype(np.float32)
        return scene.test_occlusions(o3d.core.Tensor(rays)).numpy().astype(bool)

    return occluded


def _triangle(mesh: trimesh.Trimesh):
    from trimesh.ray.ray_triangle import RayMeshIntersector

    engine = RayMeshIntersector(mesh)

    def occluded(origins, dirs):
        return np.asarray(engine.intersects_any(origins.astype(float), dirs.astype(float)))

    return occluded


def make_occlusion_tracer(
    mesh: trimesh.Trimesh, backend: str = "auto", threads: int | None = None
) -> OcclusionTracer:
    """A function ``occluded(origins, directions) -> (n,) bool`` on ``mesh``.

    Parameters
    ----------
    mesh : trimesh.Trimesh
        All occluders, body frame [m].
    backend : {"auto", "embreex", "open3d", "triangle"}
    threads : int, optional
        Threads over ray chunks (embreex; open3d threads itself and trimesh's
        engine is not thread-safe, so both run as one call).

    Returns
    -------
    callable
        ``origins : (n, 3) float32 [m]``, ``directions : (n, 3) float32``
        (unit) -> ``(n,) bool``, True where the ray hits a triangle. Its
        ``submit(origins, directions)`` starts the call and returns a
        function that waits for the answers (the arrays must stay unchanged
        until then).

    Raises
    ------
    InputError
        Unknown or unavailable backend.
    """
    name = default_backend() if backend == "auto" else backend
    if name not in BACKENDS:
        raise InputError(
            f"expected one of auto, {', '.join(BACKENDS)}, got {backend!r}", field="backend"
        )
    try:
        fn = _built(mesh, name)
    except (ImportError, OSError) as exc:  # OSError: a shared library missing (libusb)
        from lusee_geom.backends import unusable_reason

        raise InputError(
            f"ray backend {name!r} is not available: {unusable_reason(exc)}", field="backend"
        ) from None
    # open3d threads itself; trimesh's rtree index is not thread-safe (segfaults)
    n_threads = _threads(threads) if name == "embreex" else 1
    return _Tracer(fn, n_threads)
