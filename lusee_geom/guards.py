"""Size guards: refuse, before allocating, work that would not fit in memory.

Entry points whose memory scales with user input (the time grid, the LUT grid,
input files) estimate what they need and call :func:`check_memory`, which
refuses in well under a second, with the estimate and the flag or key to
change, when the estimate exceeds :data:`MEMORY_FRACTION` of the machine's
memory (the physical memory, or a cgroup limit when lower).
"""

from __future__ import annotations

import os
from pathlib import Path

from lusee_geom.errors import InputError

__all__ = ["MEMORY_FRACTION", "check_memory", "memory_bytes"]

#: Largest fraction of the machine's memory one computation may plan to use.
MEMORY_FRACTION: float = 0.5


def memory_bytes() -> int:
    """The machine's memory [bytes]: physical memory, or the cgroup limit when lower."""
    try:
        total = os.sysconf("SC_PAGE_SIZE") * os.sysconf("SC_PHYS_PAGES")
    except (ValueError, OSError, AttributeError):
        total = 8 * 2**30
    for f in ("/sys/fs/cgroup/memory.max", "/sys/fs/cgroup/memory/memory.limit_in_bytes"):
        try:
            text = Path(f).read_text().strip()
        except OSError:
            continue
        if text.isdigit() and 0 < int(text) < total:
            total = int(text)
    return int(total)


def _size(n: float) -> str:
    return f"{n / 2**30:.1f} GiB" if n >= 2**30 else f"{n / 2**20:.0f} MiB"


def check_memory(estimate_bytes: float, what: str, change: str, source: str | None = None) -> None:
    """Refuse work whose memory estimate exceeds :data:`MEMORY_FRACTION` of the machine's.

    Parameters
    ----------
    estimate_bytes : float
        What the work would need.
    what : str
        The work, e.g. ``"a time grid of 2.6e9 steps"``.
    change : str
        What to change, e.g. ``"a longer --step or a shorter window"``.
    source : str, optional
        The flag or key, for the message.

    Raises
    ------
    InputError
    """
    limit = MEMORY_FRACTION * memory_bytes()
    if estimate_bytes > limit:
        raise InputError(
            f"{what} needs about {_size(estimate_bytes)}, more than "
            f"{MEMORY_FRACTION:.0%} of this machine's {_size(memory_bytes())}; use {change}",
            source=source,
        )
