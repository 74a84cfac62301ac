"""Occlusion rays over one API and several backends, chosen by availability.

``embreex`` (Intel Embree 4, default), ``open3d`` (``RaycastingScene``, the
``open3d`` extra) and ``triangle`` (trimesh's pure-numpy engine, slow, for
reference). Each tracer answers one question: does a ray from an origin along
a direction hit any triangle?

embreex's ``EmbreeScene.run`` keeps the GIL for its whole ray loop, so threads
never trace at once through it. When numba is installed (the ``fast`` extra)
the ``embreex`` backend therefore calls the same Embree library (the one
embreex loaded) from a compiled loop that releases the GIL
(:func:`_embree_direct`), in packets of eight rays (``rtcOccluded8``, about
20 % faster than one by one on coherent rays), with embreex's scene flags and
ray set-up and so its answers (checked ray for ray against embreex's loop by
the tests and bench/sampled.py): the chunks of one call, and the calls of
several threads, trace in parallel. It does so for meshes of
:data:`COMPILED_MIN_TRIANGLES` or more (the compilation costs about a second,
once per process); without numba, or where the library is not found,
embreex's own loop is used.
"""

from __future__ import annotations

import ctypes
import functools
import glob
import itertools
import os
import weakref
from collections.abc import Callable
from concurrent.futures import ThreadPoolExecutor
from typing import Any

import numpy as np
import trimesh
from numpy.typing import NDArray

from lusee_geom.errors import InputError

__all__ = [
    "ALL_LAYERS",
    "BACKENDS",
    "default_backend",
    "make_layered_tracer",
    "make_occlusion_tracer",
]

BACKENDS = ("embreex", "open3d", "triangle")

#: Rays per chunk handed to one thread.
CHUNK_RAYS = 1 << 15

#: The ray mask of :meth:`_Tracer.at` by default: every layer
#: (:func:`make_layered_tracer`).
ALL_LAYERS = np.array([0xFFFFFFFF], dtype=np.uint32)
#: Layers a layered tracer can hold besides its mesh (Embree's masks are 32 bits,
#: bit 0 the mesh's).
MAX_LAYERS = 31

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
_BUILT: list[tuple[Any, str, Callable]] = []  # mesh, or (mesh, *layers) for "layered"
_BUILT_MAX = 2


def _built(mesh: Any, name: str, make: Callable[[], Callable | None] | None = None):
    """The backend's occlusion function on ``mesh``, built once per mesh object
    (the shading paths call the tracer factory on every call with the same
    scene mesh; meshes are not modified after a scene is made). ``mesh`` may be
    a tuple of meshes, the same objects in order, built by ``make`` (None, when
    it gives None, is not kept)."""
    key = mesh if isinstance(mesh, tuple) else (mesh,)
    for i, (m, n, fn) in enumerate(_BUILT):
        mk = m if isinstance(m, tuple) else (m,)
        if n == name and len(mk) == len(key) and all(a is b for a, b in zip(mk, key, strict=True)):
            _BUILT.append(_BUILT.pop(i))
            return fn
    if make is None:
        fn = {"embreex": _embreex, "open3d": _open3d, "triangle": _triangle}[name](mesh)
    else:
        fn = make()
    if fn is not None:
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


def _submit(fn, per_ray: tuple, threads: int, *shared) -> Callable[[], NDArray]:
    """Start ``fn(*chunk of each per_ray array, *shared)`` on ``CHUNK_RAYS``-ray
    chunks in the shared pool; the returned function waits for them and gives
    the ``(n,)`` answers (bool, or the dtype ``fn`` returns). One thread (or
    one chunk) runs at once, in the caller."""
    n = len(per_ray[0])
    if threads == 1 or n <= CHUNK_RAYS:
        out = fn(*per_ray, *shared)
        return lambda: out
    bounds = [*range(0, n, CHUNK_RAYS), n]
    pool = _pool(threads)
    futures = [
        (a, b, pool.submit(fn, *(x[a:b] for x in per_ray), *shared))
        for a, b in itertools.pairwise(bounds)
    ]

    def result() -> NDArray:
        parts = [f.result() for _, _, f in futures]
        out = np.empty(n, dtype=parts[0].dtype)
        for (a, b, _), part in zip(futures, parts, strict=True):
            out[a:b] = part
        return out

    return result


class _Tracer:
    """``occluded(origins, directions) -> (n,) bool``; ``submit(origins,
    directions)`` starts the same call and returns a function that waits for its
    answers, so that the caller can work while the pool's threads trace (the
    arrays must not change until then)."""

    def __init__(self, fn: Callable, threads: int) -> None:
        self._fn, self._threads = fn, threads

    @property
    def threads(self) -> int:
        """Threads one call traces on."""
        return self._threads

    @property
    def concurrent(self) -> bool:
        """Whether calls from several threads trace at once (the GIL released)."""
        return self._threads > 1 and getattr(self._fn, "releases_gil", False)

    def submit(
        self, origins: NDArray[np.float32], dirs: NDArray[np.float32]
    ) -> Callable[[], NDArray[np.bool_]]:
        return _submit(self._fn, (origins, dirs), self._threads)

    def __call__(self, origins: NDArray[np.float32], dirs: NDArray[np.float32]):
        return self.submit(origins, dirs)()

    @property
    def gathers(self) -> bool:
        """Whether :meth:`at` is available (the compiled Embree loop)."""
        return hasattr(self._fn, "at")

    def at(
        self,
        points: NDArray[np.float64],
        row: NDArray[np.intp],
        offset: NDArray[np.float64],
        dirs: NDArray[np.float32],
        drow: NDArray[np.intp],
        masks: NDArray[np.uint32] = ALL_LAYERS,
    ) -> NDArray[np.bool_]:
        """As the call with ``origins = float32(points + offset[row])`` and
        ``directions = dirs[drow]`` (``points`` (n, 3) float64, ``row``, ``drow``
        (n,) int, ``offset`` (r, 3) float64, ``dirs`` (d, 3) float32), gathered in
        the compiled loop: no (n, 3) origin and direction arrays are made. Ray
        ``i`` has the mask ``masks[row[i] % len(masks)]`` (m,) uint32
        (:func:`make_layered_tracer`)."""
        per_ray = (
            np.ascontiguousarray(points, dtype=np.float64),
            np.ascontiguousarray(row, dtype=np.intp),
            np.ascontiguousarray(drow, dtype=np.intp),
        )
        return _submit(self._fn.at, per_ray, self._threads, offset, dirs, masks)()

    def crossings(
        self,
        a: NDArray[np.float64],
        b: NDArray[np.float64],
        row: NDArray[np.intp],
        offset: NDArray[np.float64],
        dirs: NDArray[np.float32],
        drow: NDArray[np.intp],
        lit_a: NDArray[np.bool_],
        rounds: int,
        masks: NDArray[np.uint32] = ALL_LAYERS,
    ) -> NDArray[np.float64]:
        """Where the lit state changes on the segments ``a -> b`` (n, 3) float64
        [m] whose state at ``a`` is ``lit_a`` (n,) (not hit: lit), as fractions
        (n,) of the way: ``rounds`` halvings, each a ray of :meth:`at` from the
        middle of the bracket (the answer: the last bracket's middle), all in the
        compiled loop (only where :attr:`bisects`)."""
        per_ray = (
            np.ascontiguousarray(a, dtype=np.float64),
            np.ascontiguousarray(b, dtype=np.float64),
            np.ascontiguousarray(row, dtype=np.intp),
            np.ascontiguousarray(drow, dtype=np.intp),
            np.ascontiguousarray(lit_a, dtype=np.bool_),
        )
        return _submit(
            self._fn.crossings, per_ray, self._threads, offset, dirs, masks, int(rounds)
        )()

    @property
    def bisects(self) -> bool:
        """Whether :meth:`crossings` is available (the compiled Embree loop)."""
        return hasattr(self._fn, "crossings")


#: Meshes of at least this many triangles are traced through the compiled loop
#: (:func:`_embree_direct`); smaller ones too once it is compiled in the process.
#: Below it embreex's loop: numba's import and the compilation (about 1.3 s, once
#: per process) would outweigh what small meshes trace.
COMPILED_MIN_TRIANGLES = 5_000


def _compiled_for(mesh: trimesh.Trimesh) -> bool:
    """Whether ``mesh`` is traced through the compiled loop (when it is available)."""
    return len(mesh.faces) >= COMPILED_MIN_TRIANGLES or bool(_direct_kernel.cache_info().currsize)


def _embreex(mesh: trimesh.Trimesh):
    if _compiled_for(mesh):
        direct = _embree_direct(mesh)
        if direct is not None:
            return direct
    return _embreex_run(mesh)


def _embreex_run(mesh: trimesh.Trimesh):
    """embreex's ``EmbreeScene.run`` (holds the GIL while it traces)."""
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


#: Embree 4 constants (rtcore_common.h, rtcore_buffer.h, rtcore_geometry.h,
#: rtcore_scene.h), as embreex's TriangleMesh and EmbreeScene(robust=True) use them.
_RTC_GEOMETRY_TYPE_TRIANGLE = 0
_RTC_BUFFER_TYPE_INDEX = 0
_RTC_BUFFER_TYPE_VERTEX = 1
_RTC_FORMAT_UINT3 = 0x5003
_RTC_FORMAT_FLOAT3 = 0x9003
_RTC_SCENE_FLAG_ROBUST = 1 << 2
#: embreex's ray: tnear 0, tfar 1e37, mask all ones, time and flags 0.
_RAY_TFAR = np.float32(1e37)
#: Rays per ``rtcOccluded8`` packet (consecutive rays of a call: the callers order
#: them by step and place, so that a packet's rays run close together).
_PACKET = 8


def _embree_library() -> ctypes.CDLL | None:
    """The Embree 4 shared library embreex loaded (opened again: one copy in the
    process), or None when it cannot be found."""
    import embreex.rtcore_scene  # loads the library

    path = None
    try:
        with open("/proc/self/maps") as f:
            for line in f:
                if "libembree4" in line:
                    path = line.split(None, 5)[-1].strip()
                    break
    except OSError:
        pass
    if path is None:
        import embreex

        site = os.path.dirname(os.path.dirname(embreex.__file__))
        for pattern in ("embreex.libs/libembree4*", "embreex/.dylibs/libembree4*"):
            found = sorted(glob.glob(os.path.join(site, pattern)))
            if found:
                path = found[0]
                break
    if path is None:
        return None
    lib = ctypes.CDLL(path)
    vp, u64 = ctypes.c_void_p, ctypes.c_uint64
    for name, args, res in (
        ("rtcNewDevice", [ctypes.c_char_p], vp),
        ("rtcReleaseDevice", [vp], None),
        ("rtcNewScene", [vp], vp),
        ("rtcReleaseScene", [vp], None),
        ("rtcSetSceneFlags", [vp, ctypes.c_int], None),
        ("rtcCommitScene", [vp], None),
        ("rtcNewGeometry", [vp, ctypes.c_int], vp),
        (
            "rtcSetNewGeometryBuffer",
            [vp, ctypes.c_int, ctypes.c_uint, ctypes.c_int, ctypes.c_size_t, ctypes.c_size_t],
            vp,
        ),
        ("rtcCommitGeometry", [vp], None),
        ("rtcAttachGeometry", [vp, vp], ctypes.c_uint),
        ("rtcReleaseGeometry", [vp], None),
        ("rtcSetGeometryMask", [vp, ctypes.c_uint], None),
        # pointers as 64-bit integers: the compiled loop passes addresses
        ("rtcOccluded8", [u64, u64, u64, u64], None),
    ):
        fn = getattr(lib, name)
        fn.argtypes, fn.restype = args, res
    return lib


@functools.cache
def _direct_kernel() -> tuple[ctypes.CDLL, Callable, Callable, Callable] | None:
    """The library and the compiled ray loops ``kernel(scene, origins, dirs, out)``,
    ``kernel_at`` (origins and directions gathered) and ``kernel_bisect``
    (crossings located on segments; no GIL), or None without numba or the
    library."""
    try:
        import numba
    except ImportError:
        return None
    lib = _embree_library()
    if lib is None:
        return None
    occluded8 = lib.rtcOccluded8
    tfar = _RAY_TFAR
    w = _PACKET

    @numba.njit(nogil=True, cache=False)
    def packet():
        """One RTCRay8 (12 fields of 8, 64-byte aligned), its uint32 view and its
        valid mask."""
        buf = np.zeros(12 * w + 16, np.float32)
        k = (-buf.ctypes.data % 64) // 4
        ray = buf[k : k + 12 * w]
        vbuf = np.zeros(w + 16, np.int32)
        k = (-vbuf.ctypes.data % 64) // 4
        return ray, ray.view(np.uint32), vbuf[k : k + w]

    @numba.njit(nogil=True, cache=False)
    def trace(scene, ray, bits, valid, m, out, a):
        """The packet's other fields as embreex sets them (the masks, set by the
        caller, aside), its first ``m`` rays valid; traced, their answers into
        ``out[a:a + m]``."""
        for q in range(w):
            valid[q] = -1 if q < m else 0
            ray[3 * w + q], ray[7 * w + q], ray[8 * w + q] = 0.0, 0.0, tfar  # tnear, time
            bits[10 * w + q], bits[11 * w + q] = 0, 0
        occluded8(valid.ctypes.data, scene, ray.ctypes.data, 0)
        for q in range(m):
            out[a + q] = ray[8 * w + q] < 0.0  # Embree 4 sets tfar to -inf on a hit

    @numba.njit(nogil=True, cache=False)
    def kernel(scene, origins, dirs, out):
        ray, bits, valid = packet()
        step = 0 if dirs.shape[0] == 1 else 1
        n = origins.shape[0]
        for a in range(0, n, w):
            m = min(w, n - a)
            for q in range(w):
                i = a + min(q, m - 1)
                j = i * step
                ray[q], ray[w + q], ray[2 * w + q] = origins[i, 0], origins[i, 1], origins[i, 2]
                ray[4 * w + q], ray[5 * w + q], ray[6 * w + q] = dirs[j, 0], dirs[j, 1], dirs[j, 2]
                bits[9 * w + q] = 0xFFFFFFFF
            trace(scene, ray, bits, valid, m, out, a)

    @numba.njit(nogil=True, cache=False)
    def kernel_at(scene, points, row, drow, offset, dirs, masks, out):
        # as kernel, ray i from float32(points[i] + offset[row[i]]) along dirs[drow[i]],
        # with mask masks[row[i] % len(masks)]
        ray, bits, valid = packet()
        n = points.shape[0]
        k = masks.shape[0]
        for a in range(0, n, w):
            m = min(w, n - a)
            for q in range(w):
                i = a + min(q, m - 1)
                r, j = row[i], drow[i]
                ray[q] = np.float32(points[i, 0] + offset[r, 0])
                ray[w + q] = np.float32(points[i, 1] + offset[r, 1])
                ray[2 * w + q] = np.float32(points[i, 2] + offset[r, 2])
                ray[4 * w + q], ray[5 * w + q], ray[6 * w + q] = dirs[j, 0], dirs[j, 1], dirs[j, 2]
                bits[9 * w + q] = masks[r % k]
            trace(scene, ray, bits, valid, m, out, a)

    @numba.njit(nogil=True, cache=False)
    def kernel_bisect(scene, a, b, row, drow, lit_a, offset, dirs, masks, rounds, out):
        # crossings on segments a -> b as fractions f: rounds halvings, each tracing
        # float32(a + f (b - a) + offset[row]) along dirs[drow] with kernel_at's masks
        ray, bits, valid = packet()
        lo, hi = np.empty(w), np.empty(w)
        occ = np.empty(w, np.bool_)
        n = a.shape[0]
        k = masks.shape[0]
        for s0 in range(0, n, w):
            m = min(w, n - s0)
            for q in range(w):
                i = s0 + min(q, m - 1)
                j = drow[i]
                lo[q], hi[q] = 0.0, 1.0
                ray[4 * w + q], ray[5 * w + q], ray[6 * w + q] = dirs[j, 0], dirs[j, 1], dirs[j, 2]
                bits[9 * w + q] = masks[row[i] % k]
            for _ in range(rounds):
                for q in range(w):
                    i = s0 + min(q, m - 1)
                    r = row[i]
                    f = 0.5 * (lo[q] + hi[q])
                    ray[q] = np.float32(a[i, 0] + f * (b[i, 0] - a[i, 0]) + offset[r, 0])
                    ray[w + q] = np.float32(a[i, 1] + f * (b[i, 1] - a[i, 1]) + offset[r, 1])
                    ray[2 * w + q] = np.float32(a[i, 2] + f * (b[i, 2] - a[i, 2]) + offset[r, 2])
                trace(scene, ray, bits, valid, m, occ, 0)
                for q in range(m):
                    f = 0.5 * (lo[q] + hi[q])
                    if (not occ[q]) == lit_a[s0 + q]:
                        lo[q] = f
                    else:
                        hi[q] = f
            for q in range(m):
                out[s0 + q] = 0.5 * (lo[q] + hi[q])

    return lib, kernel, kernel_at, kernel_bisect


class _DirectScene:
    """An Embree device and committed scene of one mesh, released with this object;
    ``layers``: further meshes, layer ``k`` with geometry mask ``2 << k`` (the mesh:
    1), traced by the rays whose masks have that bit."""

    def __init__(
        self, lib: ctypes.CDLL, mesh: trimesh.Trimesh, layers: tuple[trimesh.Trimesh, ...] = ()
    ) -> None:
        self.device = lib.rtcNewDevice(None)
        if not self.device:
            raise OSError("rtcNewDevice failed")
        self.scene = lib.rtcNewScene(self.device)
        weakref.finalize(self, _release, lib, self.device, self.scene)
        lib.rtcSetSceneFlags(self.scene, _RTC_SCENE_FLAG_ROBUST)
        for k, m in enumerate((mesh, *layers)):
            self._attach(lib, m, 1 << k)
        lib.rtcCommitScene(self.scene)

    def _attach(self, lib: ctypes.CDLL, mesh: trimesh.Trimesh, mask: int) -> None:
        geom = lib.rtcNewGeometry(self.device, _RTC_GEOMETRY_TYPE_TRIANGLE)
        v = np.asarray(mesh.vertices, dtype=np.float32)
        f = np.asarray(mesh.faces, dtype=np.uint32)
        vb = lib.rtcSetNewGeometryBuffer(
            geom, _RTC_BUFFER_TYPE_VERTEX, 0, _RTC_FORMAT_FLOAT3, 16, len(v)
        )
        ib = lib.rtcSetNewGeometryBuffer(
            geom, _RTC_BUFFER_TYPE_INDEX, 0, _RTC_FORMAT_UINT3, 12, len(f)
        )
        if not vb or not ib:
            lib.rtcReleaseGeometry(geom)
            raise OSError("rtcSetNewGeometryBuffer failed")
        vbuf = np.ctypeslib.as_array((ctypes.c_float * (4 * len(v))).from_address(vb))
        vbuf.reshape(-1, 4)[:, :3] = v
        np.ctypeslib.as_array((ctypes.c_uint32 * (3 * len(f))).from_address(ib))[:] = f.ravel()
        lib.rtcSetGeometryMask(geom, mask)
        lib.rtcCommitGeometry(geom)
        lib.rtcAttachGeometry(self.scene, geom)
        lib.rtcReleaseGeometry(geom)


def _release(lib: ctypes.CDLL, device: int, scene: int) -> None:
    lib.rtcReleaseScene(scene)
    lib.rtcReleaseDevice(device)


def _embree_direct(mesh: trimesh.Trimesh, layers: tuple[trimesh.Trimesh, ...] = ()):
    """``occluded(origins, dirs)`` through the compiled loop (see the module
    docstring), or None when numba or the library is missing; with ``layers``
    (:class:`_DirectScene`) or None when Embree ignores ray masks."""
    got = _direct_kernel()
    if got is None or (layers and not _masks_work()):
        return None
    lib, kernel, kernel_at, kernel_bisect = got
    built = _DirectScene(lib, mesh, layers)

    def occluded(origins, dirs):
        o = np.ascontiguousarray(origins, dtype=np.float32)
        d = np.ascontiguousarray(dirs, dtype=np.float32)
        out = np.empty(len(o), dtype=bool)
        if len(o):
            kernel(built.scene, o, d, out)
        return out

    def occluded_at(points, row, drow, offset, dirs, masks=ALL_LAYERS):
        out = np.empty(len(points), dtype=bool)
        if len(points):
            kernel_at(built.scene, points, row, drow, offset, dirs, masks, out)
        return out

    def crossings(a, b, row, drow, lit_a, offset, dirs, masks, rounds):
        out = np.empty(len(a))
        if len(a):
            kernel_bisect(built.scene, a, b, row, drow, lit_a, offset, dirs, masks, rounds, out)
        return out

    occluded.releases_gil = True  # read by _Tracer.concurrent
    occluded.at = occluded_at  # read by _Tracer.at
    occluded.crossings = crossings  # read by _Tracer.crossings
    return occluded


@functools.cache
def _masks_work() -> bool:
    """Whether the Embree library honours ray masks (a build option): a triangle
    of layer 1 must stop a ray of mask 2 and not one of mask 1."""
    lib, _, kernel_at, _ = _direct_kernel()
    tri = trimesh.Trimesh([[-1, -1, 1], [1, -1, 1], [0, 1, 1]], [[0, 1, 2]], process=False)
    empty = trimesh.Trimesh(np.zeros((3, 3)), [[0, 1, 2]], process=False)  # degenerate
    built = _DirectScene(lib, empty, (tri,))
    out = np.empty(2, dtype=bool)
    kernel_at(
        built.scene, np.zeros((2, 3)), np.array([0, 1]), np.zeros(2, dtype=np.intp),
        np.zeros((2, 3)), np.array([[0, 0, 1]], dtype=np.float32),
        np.array([1, 2], dtype=np.uint32), out,
    )  # fmt: skip
    return bool(not out[0] and out[1])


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


def make_layered_tracer(
    mesh: trimesh.Trimesh,
    layers: tuple[trimesh.Trimesh, ...],
    backend: str = "auto",
    threads: int | None = None,
) -> _Tracer | None:
    """One tracer over ``mesh`` and further meshes ``layers`` that each ray sees
    or not by its mask (Embree ray masks, through the compiled loop), or None
    where that is not available (another backend, no numba, a library built
    without ray masks).

    Parameters
    ----------
    mesh : trimesh.Trimesh
        The occluders every ray sees: mask bit 0.
    layers : tuple of trimesh.Trimesh
        Layer ``k`` is seen by the rays whose mask has bit ``k + 1``.
    backend, threads
        As :func:`make_occlusion_tracer`.

    Returns
    -------
    _Tracer or None
        Its :meth:`_Tracer.at` takes ``masks`` (m,) uint32: ray ``i`` has mask
        ``masks[row[i] % m]``; the plain call sees every layer. None also for
        no layers or more than :data:`MAX_LAYERS`.
    """
    name = default_backend() if backend == "auto" else backend
    if name != "embreex" or not 0 < len(layers) <= MAX_LAYERS or not _compiled_for(mesh):
        return None
    fn = _built((mesh, *layers), "layered", lambda: _embree_direct(mesh, tuple(layers)))
    return None if fn is None else _Tracer(fn, _threads(threads))
