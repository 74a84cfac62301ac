"""The one switch for the toolkit's compiled (numba) kernels.

``LUSEE_SIM_BACKEND`` (:data:`BACKEND_ENV`) chooses between numba-compiled scalar
loops and the vectorised NumPy code they replace: the string searches of
:mod:`lusee_sim.string`, the panel temperature integrator of
:mod:`lusee_sim.panel_thermal`, the photocurrent table of
:mod:`lusee_sim.efficiency` and the lookup-table interpolation of
:mod:`lusee_geom.lut`. Each compiled kernel gives the NumPy code's floats or
states how far it may differ, and is tested against it.

numba's on-disk cache stays off: its index is a pickle, and nothing a user can
hand the toolkit executes on load. Each process compiles its kernels at their
first use (seconds of CPU).
"""

from __future__ import annotations

import os
import threading
from collections.abc import Callable
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from lusee_geom.errors import InputError

__all__ = ["BACKEND_ENV", "compiled_once", "numba_jit", "writable"]

#: Environment variable that selects the compiled kernels: ``"numpy"`` keeps the
#: vectorised NumPy paths even when numba is installed; unset or ``"auto"`` compiles
#: the scalar kernels with numba when it can be imported (never with numba's
#: on-disk cache, whose index is a pickle); ``"numba"`` requires numba.
BACKEND_ENV = "LUSEE_SIM_BACKEND"


def numba_jit() -> Callable[[Callable[..., Any]], Callable[..., Any]] | None:
    """``numba.njit(cache=False, nogil=True)`` per :data:`BACKEND_ENV`, or None.

    The one switch for the compiled kernels (see the module docstring): None with
    ``LUSEE_SIM_BACKEND=numpy`` or, under ``auto``, when numba is not installed.

    Raises
    ------
    InputError
        For another value of the variable, or ``numba`` without numba installed.
    """
    choice = os.environ.get(BACKEND_ENV, "auto").strip().lower()
    if choice not in ("auto", "numba", "numpy"):
        raise InputError(f"expected 'auto', 'numba' or 'numpy', got {choice!r}", field=BACKEND_ENV)
    if choice == "numpy":
        return None
    try:
        import numba
    except ImportError:
        if choice == "numba":
            raise InputError("numba is not installed", field=BACKEND_ENV) from None
        return None
    return numba.njit(cache=False, nogil=True)


#: Kernels built by :func:`compiled_once`, by name (one process's), and the lock
#: that builds each once when threads ask at once (``sampled``'s chunk threads).
_BUILT: dict[str, Any] = {}
_BUILD_LOCK = threading.Lock()


def compiled_once(name: str, build: Callable[[Callable[..., Any]], Any]) -> Any | None:
    """The kernel ``build(numba_jit())``, built once per process under ``name``, or
    None when :func:`numba_jit` is None (the NumPy paths are used then).

    Parameters
    ----------
    name : str
        The kernel's name, unique in the toolkit (e.g. ``"lusee_geom.lut.interp"``).
    build : callable
        Takes the ``jit`` decorator and returns the kernel (or a namespace of them).
    """
    jit = numba_jit()
    if jit is None:
        return None
    if name not in _BUILT:
        with _BUILD_LOCK:
            if name not in _BUILT:
                _BUILT[name] = build(jit)
    return _BUILT[name]


def writable(x: ArrayLike) -> NDArray[np.float64]:
    """``x`` as a writable C-contiguous float64 array, copied only when it is not one.

    numba compiles a kernel once per argument type, and an array's type includes its
    layout and its read-only flag (a broadcast view is read-only): every caller hands
    the kernels this one type, the one their ``compile_*`` functions compile, so no
    second compilation happens inside a task.
    """
    return np.require(x, dtype=np.float64, requirements=["C", "W"])
