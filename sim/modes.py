"""Operating modes: component powers and each mode's fraction of them.

A :class:`ModeSet` holds the components' nominal powers and, per mode of
:data:`lusee_sim.instrument.MODE_NAMES`, the fraction of each it draws; the bus load
is ``(1 + margin)`` times the sum. Defaults: :mod:`lusee_sim.instrument` (the
paper's component list and the modes) and :data:`lusee_sim.loads.LOAD_MARGIN`.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass

import numpy as np
from lusee_sim.instrument import MODE_NAMES
from lusee_sim.loads import LOAD_MARGIN
from numpy.typing import NDArray

from lusee_geom.errors import InputError

__all__ = ["ModeSet"]


# ---------------------------------------------------------------------------
# Modes
# ---------------------------------------------------------------------------


@dataclass(frozen=True)
class ModeSet:
    """Component powers and the modes as fractions of them.

    Attributes
    ----------
    components : tuple of str
    nominal_W : (n_comp,) float [W]
    fractions : (n_modes, n_comp) float [-]
        Row ``i`` is mode :data:`lusee_sim.instrument.MODE_NAMES` ``[i]``.
    margin : float [-]
        Load margin: bus load = ``(1 + margin)`` x component sum.
    """

    components: tuple[str, ...]
    nominal_W: NDArray[np.float64]
    fractions: NDArray[np.float64]
    margin: float = LOAD_MARGIN

    @classmethod
    def from_tables(
        cls,
        component_power_W: Mapping[str, float],
        mode_fractions: Mapping[str, Mapping[str, float]],
        margin: float = LOAD_MARGIN,
        *,
        source: str | None = None,
    ) -> ModeSet:
        """Modes from component powers and per-mode component fractions.

        Parameters
        ----------
        component_power_W : mapping of str to float [W]
            Merged over the defaults (:data:`lusee_sim.instrument.COMPONENT_POWER_W`
            and the battery heater).
        mode_fractions : mapping of mode name to (component -> fraction [-])
            One entry per mode of :data:`lusee_sim.instrument.MODE_NAMES`; a mode
            left out keeps its default.
        margin : float [-]
        source : str, optional
            Where the tables came from, for error messages.

        Raises
        ------
        InputError
            A mode naming an unknown component (names ``modes.NAME``), or a
            component power naming an unknown component (``loads.component_power_W``).
        """
        from lusee_sim.instrument import BATTERY_HEATER_W, COMPONENT_POWER_W, MODE_COMPONENTS

        defaults = {**COMPONENT_POWER_W, "heater": BATTERY_HEATER_W}
        powers = {**defaults, **component_power_W}
        components = tuple(powers)
        fractions = np.zeros((len(MODE_NAMES), len(components)))
        for i, name in enumerate(MODE_NAMES):
            table = mode_fractions.get(name, MODE_COMPONENTS[name])
            for comp, frac in table.items():
                if comp not in powers:
                    raise InputError(
                        f"unknown component {comp!r}; known: {', '.join(components)} "
                        "(add it to loads.component_power_W)",
                        source=source,
                        field=f"modes.{name}",
                    )
                fractions[i, components.index(comp)] = float(frac)
        return cls(
            components=components,
            nominal_W=np.array([powers[c] for c in components], dtype=float),
            fractions=fractions,
            margin=float(margin),
        )

    def nominal_dict(self) -> dict[str, float]:
        """Component -> nominal power [W]."""
        return {c: float(w) for c, w in zip(self.components, self.nominal_W, strict=True)}

    def index(self, mode: str) -> int:
        """Integer code of a mode."""
        return MODE_NAMES.index(mode)

    def _column(self, comp: str) -> NDArray[np.float64]:
        if comp not in self.components:
            return np.zeros(len(MODE_NAMES))
        return self.fractions[:, self.components.index(comp)]

    @property
    def charging(self) -> NDArray[np.bool_]:
        """(n_modes,) bool: the PPT is on, so PV reaches the bus."""
        return self._column("PPT") > 0.0

    @property
    def spectrometer_on(self) -> NDArray[np.bool_]:
        """(n_modes,) bool: the spectrometer runs (science data)."""
        return self._column("spectrometer") > 0.0

    @property
    def tx_W(self) -> NDArray[np.float64]:
        """(n_modes,) float [W]: RF_TX power while keyed in a pass."""
        if "RF_TX" not in self.components:
            return np.zeros(len(MODE_NAMES))
        return self._column("RF_TX") * self.nominal_W[self.components.index("RF_TX")]

    @property
    def heater_W(self) -> NDArray[np.float64]:
        """(n_modes,) float [W]: the battery heater's power when its thermostat calls for
        heat (the modes with the heater on enable the thermostat)."""
        if "heater" not in self.components:
            return np.zeros(len(MODE_NAMES))
        return self._column("heater") * self.nominal_W[self.components.index("heater")]

    @property
    def base_W(self) -> NDArray[np.float64]:
        """(n_modes,) float [W]: component sum without RF_TX (no margin)."""
        return self.fractions @ self.nominal_W - self.tx_W

    def bus_load_W(self, mode: str, tx_fraction: float = 0.0) -> float:
        """Bus load of a mode [W], margin included, TX keyed for ``tx_fraction``."""
        i = self.index(mode)
        return (1.0 + self.margin) * float(self.base_W[i] + self.tx_W[i] * tx_fraction)

    def component_power_W(
        self, mode_code: NDArray[np.int_], tx_fraction: NDArray[np.float64]
    ) -> NDArray[np.float64]:
        """(n_t, n_comp) float [W]: each component's power per step (no margin)."""
        p = self.fractions[mode_code] * self.nominal_W
        if "RF_TX" in self.components:
            p[:, self.components.index("RF_TX")] *= tx_fraction
        return p
