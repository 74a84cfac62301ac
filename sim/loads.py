"""The paper's constant electrical loads (section "Power Management with Constant Loads").

One place for the component powers and the night/day sets. The paper models
the loads as constant power at the bus, one value for night and one for day,
with a 10 % uncertainty margin on the total. The day set keeps the RF receiver
and transmitter on all day (the paper's conservative constant-load model; the
ConOps model with TX only during relay passes is a separate, later model).
"""

from __future__ import annotations

import math
from collections.abc import Mapping

from lusee_sim.instrument import COMPONENT_POWER_W

from lusee_geom.errors import InputError

__all__ = [
    "COMPONENT_POWER_W",
    "DAY_COMPONENTS",
    "LOAD_MARGIN",
    "NIGHT_COMPONENTS",
    "constant_loads",
]

#: Components on during the lunar night (the core instrument).
NIGHT_COMPONENTS: tuple[str, ...] = ("PDU", "PFPS", "DCB", "spectrometer", "preamps")

#: Components on during the lunar day: the night set plus PPT, RF RX and RF TX
#: (RX and TX always on in the paper's constant-load model).
DAY_COMPONENTS: tuple[str, ...] = (*NIGHT_COMPONENTS, "PPT", "RF_RX", "RF_TX")

#: Uncertainty margin on the total load [-].
LOAD_MARGIN = 0.10


def constant_loads(
    margin: float = LOAD_MARGIN, powers: Mapping[str, float] | None = None
) -> dict[str, float]:
    """Night and day constant loads at the bus, margin included.

    Parameters
    ----------
    margin : float, optional
        Fractional uncertainty margin on the total load [-], default 0.10.
    powers : mapping, optional
        Component powers [W] replacing the paper's (missing ones keep it).

    Returns
    -------
    dict
        ``night_load_W`` and ``day_load_W``: ``(1 + margin) x`` the sum of the
        set's component powers [W]; ``night_raw_W`` and ``day_raw_W``: the sums
        without margin [W]; ``margin`` [-].

    Raises
    ------
    InputError
        If ``margin`` is negative or not finite.

    Examples
    --------
    >>> round(constant_loads()["night_load_W"], 6)
    20.031
    """
    margin = float(margin)
    if not math.isfinite(margin) or margin < 0.0:
        raise InputError(f"must be a finite number >= 0, got {margin!r}", field="margin")
    power = {**COMPONENT_POWER_W, **(powers or {})}
    night_raw_W = math.fsum(power[c] for c in NIGHT_COMPONENTS)
    day_raw_W = math.fsum(power[c] for c in DAY_COMPONENTS)
    return {
        "night_load_W": (1.0 + margin) * night_raw_W,
        "day_load_W": (1.0 + margin) * day_raw_W,
        "night_raw_W": night_raw_W,
        "day_raw_W": day_raw_W,
        "margin": margin,
    }
