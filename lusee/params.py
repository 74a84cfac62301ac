"""From a scenario to each model's parameters: the one place that reads a scenario for ``sim``.

The physics models in :mod:`sim` take plain parameters and arrays, never a
scenario; each default lives with its model (a dataclass field or a function
default) and the scenario schema (:mod:`lusee.scenario`) reads it from there.
These functions are the other direction: they turn a validated scenario's
values into the models' parameter objects, with errors that name the scenario
file and key.
"""

from __future__ import annotations

import dataclasses
from typing import Any

from lusee_sim.battery import BatteryParameters
from lusee_sim.battery_thermal import BatteryThermalParameters
from lusee_sim.conops import ConOpsLimits
from lusee_sim.instrument import MODE_NAMES
from lusee_sim.modes import ModeSet
from lusee_sim.planner import PlannerSettings
from lusee_sim.power import PVConfig
from lusee_sim.thermal import DataRates, EnclosureThermal

from lusee_geom.errors import InputError

__all__ = [
    "battery_parameters",
    "battery_thermal",
    "conops_limits",
    "data_rates",
    "enclosure_thermal",
    "mode_set",
    "model_choices_caption",
    "planner_settings",
    "pv_config",
    "relay_settings",
]


def pv_config(scenario) -> PVConfig:
    """The PV model's settings from the scenario's ``[pv]`` tables."""
    v = scenario.values

    def path(key: str) -> str:
        return str(scenario.resolve_path(v[key])) if v[key] else ""

    return PVConfig(
        model=v["pv.model"],
        life=v["pv.life"],
        dust_derate=v["pv.dust_derate"],
        radiation_derate=v["pv.radiation_derate"],
        mpp=v["pv.mpp"],
        tracker=v["pv.tracker"],
        converter_efficiency=v["pv.converter_efficiency"],
        cell={k.split(".", 2)[2]: val for k, val in v.items() if k.startswith("pv.cell.")},
        string={k.split(".", 2)[2]: val for k, val in v.items() if k.startswith("pv.string.")},
        temperature_csv=path("pv.temperature_csv"),
        efficiency_csv=path("pv.efficiency_csv"),
        iam_model=v["pv.iam_model"],
        temperature_model=v["pv.temperature_model"],
        panel_back=dict(v["pv.panel_back"]),
        efficiency_model=v["pv.efficiency_model"],
        converter_window=v["pv.converter_window"],
        min_input_V=float(v["pv.min_input_V"]),
        max_input_V=float(v["pv.max_input_V"]),
        max_input_A=float(v["pv.max_input_A"]),
        max_input_W=float(v["pv.max_input_W"]),
    )


def battery_parameters(scenario) -> BatteryParameters:
    """The battery of the scenario's ``[battery]`` table."""
    return BatteryParameters(
        capacity_Wh=scenario["battery.capacity_Wh"],
        charge_efficiency=scenario["battery.charge_efficiency"],
        discharge_efficiency=scenario["battery.discharge_efficiency"],
        soc_min=scenario["battery.soc_min"],
        soc_max=scenario["battery.soc_max"],
        self_discharge_per_day=scenario["battery.self_discharge_per_day"],
        operating_range_C=(
            scenario["battery.temperature_min_C"],
            scenario["battery.temperature_max_C"],
        ),
        charge_min_C=scenario["battery.charge_min_C"],
    )


def battery_thermal(scenario) -> BatteryThermalParameters | None:
    """The battery's thermal node of the scenario's ``[battery]`` table (None when
    ``battery.thermal_node`` is false); the heater's power is the ``heater`` component's."""
    if not scenario["battery.thermal_node"]:
        return None
    powers = {**mode_set(scenario).nominal_dict()}
    return BatteryThermalParameters(
        heat_capacity_J_K=scenario["battery.heat_capacity_J_K"],
        conductance_W_K=scenario["battery.conductance_W_K"],
        heater_power_W=powers.get("heater", 0.0),
        heater_on_C=scenario["battery.heater_on_C"],
        heater_off_C=scenario["battery.heater_off_C"],
        min_C=scenario["battery.temperature_min_C"],
        max_C=scenario["battery.temperature_max_C"],
    )


def enclosure_thermal(scenario) -> EnclosureThermal:
    """The enclosure model of the scenario's ``[thermal]`` table."""
    return EnclosureThermal(
        day_power_W=tuple(scenario["thermal.day_power_W"]),
        day_temperature_C=tuple(scenario["thermal.day_temperature_C"]),
        night_power_W=tuple(scenario["thermal.night_power_W"]),
        night_temperature_C=tuple(scenario["thermal.night_temperature_C"]),
        time_constant_s=scenario["thermal.time_constant_s"],
    )


def mode_set(scenario) -> ModeSet:
    """The modes of the scenario's ``[loads]`` and ``[modes]`` tables."""
    return ModeSet.from_tables(
        scenario["loads.component_power_W"],
        {name: scenario[f"modes.{name}"] for name in MODE_NAMES},
        scenario["loads.margin"],
        source=scenario.source_label,
    )


def _fields(cls: type, section: str, scenario) -> dict[str, Any]:
    return {f.name: scenario[f"{section}.{f.name}"] for f in dataclasses.fields(cls)}


def conops_limits(scenario) -> ConOpsLimits:
    """The DCB rules' thresholds of the scenario's ``[conops]`` table."""
    return ConOpsLimits(**_fields(ConOpsLimits, "conops", scenario))


def planner_settings(scenario) -> PlannerSettings:
    """The planner's settings of the scenario's ``[conops]`` table."""
    values = _fields(PlannerSettings, "conops", scenario)
    values["checkin_h"] = tuple(values["checkin_h"])
    return PlannerSettings(**values)


def data_rates(scenario) -> DataRates:
    """The SSD of the scenario's ``[data]`` table.

    Raises
    ------
    InputError
        ``data.initial_GB`` above ``data.capacity_GB``.
    """
    rates = DataRates(**_fields(DataRates, "data", scenario))
    if rates.initial_GB > rates.capacity_GB:
        raise InputError(
            f"expected at most data.capacity_GB ({rates.capacity_GB}), got {rates.initial_GB}",
            source=scenario.source_label,
            field="data.initial_GB",
        )
    return rates


def relay_settings(scenario) -> dict[str, Any]:
    """Keyword arguments of :func:`lusee_sim.relay.relay_passes` from the ``[relay]`` table."""
    return {
        "mask_deg": scenario["relay.mask_deg"],
        "step": scenario["relay.scan_step"],
        "rotation": scenario["relay.rotation"],
    }


def model_choices_caption(scenario, step: str | None = None) -> str:
    """One line naming the window and the model choices that shape a figure or table
    (the caption line of :func:`lusee_viz.figures.caption_line`).

    Parameters
    ----------
    scenario : lusee.scenario.Scenario
    step : str, optional
        The step actually used, when coarser than the scenario's (e.g. the trades').
    """
    sc = scenario
    return (
        f"window {sc['time.start']} to {sc['time.stop']} UTC at {step or sc['time.step']}; "
        f"{sc['shading.method']} shadows, {sc['shading.sun_disk']} sun; "
        f"PV {sc['pv.model']} model ({sc['pv.life']}), {sc['pv.temperature_model']} "
        f"temperature, MPP {sc['pv.mpp']}; turntable {sc['assembly.turntable_deg']:g} deg"
    )
