"""The instrument's electrical components and operating modes: the one place for their defaults.

The component powers are the paper's list (section "Power Management with
Constant Loads"); the battery heater's power is a modelling choice (the paper
says only "a small heating element"). A mode is the fraction of each
component's nominal power it draws (1 = on, 0 or absent = off); the PFPS
share that runs the spectrometer is two thirds of the PFPS's 6 W (a
modelling choice: Powersave turns the spectrometer "and its PFPS share" off).

Mode semantics (the simulator in :mod:`lusee_sim.conops` relies on them):

* a mode with the PPT on has the peak power tracker running, so the PV array
  can feed the bus and charge the battery; with the PPT off (Science by day:
  the MPPT is not clocked to the PFPS) charging pauses;
* RF_TX is keyed only while the relay is in view, so its power is scaled by
  the fraction of the step inside a relay pass;
* the two safe modes are SafeSurvival (night: spectrometer off, heater on)
  and SafeContact (day: spectrometer off, receiver on, charging, TX during
  passes: re-establish contact first).

The scenario's ``[loads]`` and ``[modes]`` tables override these.
"""

from __future__ import annotations

from types import MappingProxyType

__all__ = [
    "BATTERY_HEATER_W",
    "COMPONENT_POWER_W",
    "MODE_COMPONENTS",
    "MODE_NAMES",
    "PFPS_CORE_FRACTION",
    "SAFE_MODES",
]

#: Component powers [W] (paper list, in its order).
COMPONENT_POWER_W: MappingProxyType[str, float] = MappingProxyType(
    {
        "PPT": 1.8,  # peak power tracker
        "PDU": 0.1,  # power distribution unit
        "PFPS": 6.0,  # picket fence power supply
        "DCB": 2.0,  # digital control board
        "spectrometer": 9.25,  # spectrometer module (SPT)
        "preamps": 0.86,  # preamplifier modules
        "RF_RX": 5.3,  # radio receiver
        "RF_TX": 13.7,  # radio transmitter
    }
)

#: Battery heater power [W] (modelling choice: "a small heating element").
BATTERY_HEATER_W: float = 1.0

#: Fraction of the PFPS left on with the spectrometer off [-] (modelling choice).
PFPS_CORE_FRACTION: float = 1.0 / 3.0

_CORE = {"PDU": 1.0, "DCB": 1.0, "preamps": 1.0}

#: Default modes: component -> fraction of its nominal power.
MODE_COMPONENTS: MappingProxyType[str, MappingProxyType[str, float]] = MappingProxyType(
    {
        name: MappingProxyType(parts)
        for name, parts in {
            "Maintenance": {**_CORE, "PFPS": 1.0, "spectrometer": 1.0, "PPT": 1.0, "RF_RX": 1.0},
            "Transmission": {
                **_CORE,
                "PFPS": 1.0,
                "spectrometer": 1.0,
                "PPT": 1.0,
                "RF_RX": 1.0,
                "RF_TX": 1.0,
            },
            "Science": {**_CORE, "PFPS": 1.0, "spectrometer": 1.0},
            "Powersave": {**_CORE, "PFPS": PFPS_CORE_FRACTION, "heater": 1.0},
            "SafeSurvival": {**_CORE, "PFPS": PFPS_CORE_FRACTION, "heater": 1.0},
            "SafeContact": {
                **_CORE,
                "PFPS": PFPS_CORE_FRACTION,
                "PPT": 1.0,
                "RF_RX": 1.0,
                "RF_TX": 1.0,
                "heater": 1.0,
            },
        }.items()
    }
)

#: The mode names, in a fixed order (their integer codes in outputs).
MODE_NAMES: tuple[str, ...] = tuple(MODE_COMPONENTS)

#: The safe modes.
SAFE_MODES: tuple[str, ...] = ("SafeSurvival", "SafeContact")
