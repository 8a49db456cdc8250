"""The energy summary of a drive-cycle run (``elevesc run --summary``).

It reads a :class:`~eleves_cir.stepping.solver.Result` by the names of its columns.  A netlist opts in by
naming its outputs after this convention (SI units; every column is optional, a figure whose
columns are missing is left out):

=====================  ======  ==================================================================
column                 unit    meaning
=====================  ======  ==================================================================
``v``                  m/s     vehicle speed
``v_ref``              m/s     target speed (the cycle); with ``v``: the speed-tracking error
``x``                  m       distance travelled (else the integral of ``v``)
``soc``                1       battery state of charge
``E_batt_out``         J       energy out of the battery, cumulative (non-decreasing)
``E_batt_in``          J       energy back into the battery, cumulative (regeneration)
``P_batt``             W       battery power, positive discharging (used when the two above
                               are missing: its positive and negative parts are integrated)
``E_wheel_out``        J       tractive energy at the tyres, cumulative (``P_wheel`` likewise)
``E_wheel_in``         J       braking energy at the tyres, cumulative
``E_road``             J       energy into the road loads: aerodynamic drag, rolling resistance,
                               grade (``P_road`` likewise)
``E_kin``              J       kinetic energy stored (vehicle and rotating parts), at each sample
``E_loss_<name>``      J       energy lost in component ``<name>``, cumulative (``P_loss_<name>``
                               [W] likewise)
=====================  ======  ==================================================================

Cumulative energies are best integrated by the net itself, as states (``.state e = 0`` and
``der(e) = ...``): the solver integrates them at its step, so the figures do not depend on the
output interval.  A power column is integrated here from the recorded samples (trapezoidal
rule), which is only as good as the output interval.  What "battery energy" means is the
netlist's choice (netlists/ev_udds.cir takes the power of the cells' EMF, voc·I, so that the
battery's own resistance counts as a loss); the summary reports it as given.

The energy balance, when ``E_road`` and ``E_kin`` are present, is

    battery out - battery back = road loads + Σ losses + (E_kin(end) - E_kin(start)) + residual

and the summary reports the residual, absolute and relative to the energy out of the battery.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from ..stepping.solver import Result

LOSS_E = "E_loss_"
LOSS_P = "P_loss_"


def _trapz(y: np.ndarray, t: np.ndarray) -> float:
    if len(t) < 2:
        return 0.0
    return float(np.sum(0.5 * (y[1:] + y[:-1]) * np.diff(t)))


def _span(col: np.ndarray) -> float:
    return float(col[-1] - col[0]) if len(col) else 0.0


def _flow(res: Result, what: str) -> tuple[float, float, str] | None:
    """(energy out, energy in, source) of ``what`` (batt, wheel): cumulative columns first."""
    cols = res.columns
    t = cols["time"]
    e_out, e_in, p = f"E_{what}_out", f"E_{what}_in", f"P_{what}"
    if e_out in cols or e_in in cols:
        out = _span(cols[e_out]) if e_out in cols else 0.0
        back = _span(cols[e_in]) if e_in in cols else 0.0
        return out, back, "integrated by the net"
    if p in cols:
        P = cols[p]
        return (_trapz(np.maximum(P, 0.0), t), _trapz(np.maximum(-P, 0.0), t),
                "integrated from the samples")
    return None


def _energy(res: Result, e_name: str, p_name: str) -> float | None:
    cols = res.columns
    if e_name in cols:
        return _span(cols[e_name])
    if p_name in cols:
        return _trapz(cols[p_name], cols["time"])
    return None


def summarize(result: Result) -> dict[str, Any]:
    """The figures of a drive-cycle run, as a JSON-ready dict (SI units: m, s, J; Wh/km).

    Keys (present when their columns are): ``duration_s``, ``distance_m``, ``battery_out_J``,
    ``battery_in_J``, ``battery_net_J``, ``Wh_per_km``, ``soc_start``, ``soc_end``,
    ``speed_error_max_mps``, ``speed_error_max_at_s``, ``wheel_out_J``, ``wheel_in_J``,
    ``regen_of_braking`` (energy back into the battery over the braking energy at the tyres; the
    rotating inertias give back their kinetic energy without passing the tyres, so it may exceed
    the efficiency of the chain from the tyres to the battery),
    ``road_J``, ``kinetic_change_J``, ``losses_J`` (name -> J), ``balance_residual_J``,
    ``balance_residual_rel``, ``sources`` (how each energy was obtained).
    """
    cols = result.columns
    t = cols["time"]
    out: dict[str, Any] = {"duration_s": float(t[-1] - t[0]) if len(t) else 0.0}
    sources: dict[str, str] = {}
    if "x" in cols:
        out["distance_m"] = _span(cols["x"])
    elif "v" in cols:
        out["distance_m"] = _trapz(cols["v"], t)
    batt = _flow(result, "batt")
    if batt is not None:
        out["battery_out_J"], out["battery_in_J"], sources["battery"] = batt
        out["battery_net_J"] = batt[0] - batt[1]
        if out.get("distance_m", 0.0) > 0:
            out["Wh_per_km"] = out["battery_net_J"] / 3600.0 / (out["distance_m"] / 1000.0)
    if "soc" in cols and len(t):
        out["soc_start"] = float(cols["soc"][0])
        out["soc_end"] = float(cols["soc"][-1])
    if "v" in cols and "v_ref" in cols and len(t):
        err = np.abs(cols["v"] - cols["v_ref"])
        k = int(np.argmax(err))
        out["speed_error_max_mps"] = float(err[k])
        out["speed_error_max_at_s"] = float(t[k])
    wheel = _flow(result, "wheel")
    if wheel is not None:
        out["wheel_out_J"], out["wheel_in_J"], sources["wheel"] = wheel
        if batt is not None and wheel[1] > 0:
            out["regen_of_braking"] = batt[1] / wheel[1]
    road = _energy(result, "E_road", "P_road")
    if road is not None:
        out["road_J"] = road
    if "E_kin" in cols:
        out["kinetic_change_J"] = _span(cols["E_kin"])
    losses: dict[str, float] = {}
    for name in result.names:
        if name.startswith(LOSS_E):
            losses[name[len(LOSS_E):]] = _span(cols[name])
            sources.setdefault("losses", "integrated by the net")
    for name in result.names:
        if name.startswith(LOSS_P) and name[len(LOSS_P):] not in losses:
            losses[name[len(LOSS_P):]] = _trapz(cols[name], t)
            sources["losses"] = "integrated from the samples"
    if losses:
        out["losses_J"] = dict(sorted(losses.items()))
    if batt is not None and road is not None and "kinetic_change_J" in out:
        residual = out["battery_net_J"] - (road + sum(losses.values()) + out["kinetic_change_J"])
        out["balance_residual_J"] = residual
        out["balance_residual_rel"] = residual / batt[0] if batt[0] > 0 else math.nan
    out["sources"] = sources
    return out


def _kwh(j: float) -> str:
    return f"{j / 3.6e6:9.4f} kWh"


def format_summary(s: dict[str, Any], title: str | None = None) -> str:
    """A plain-text table of :func:`summarize`'s figures."""
    lines = [title or "summary"]

    def row(label: str, value: str) -> None:
        lines.append(f"  {label:<32} {value}")

    row("duration", f"{s['duration_s']:9.1f} s")
    if "distance_m" in s:
        row("distance", f"{s['distance_m'] / 1000:9.4f} km")
    if "battery_out_J" in s:
        row("battery energy out", _kwh(s["battery_out_J"]))
        row("battery energy back (regen)", _kwh(s["battery_in_J"]))
        row("battery energy, net", _kwh(s["battery_net_J"]))
    if "Wh_per_km" in s:
        row("consumption", f"{s['Wh_per_km']:9.2f} Wh/km")
    if "soc_end" in s:
        row("state of charge", f"{s['soc_start']:9.4f} -> {s['soc_end']:.4f}")
    if "speed_error_max_mps" in s:
        row("worst speed-tracking error", f"{s['speed_error_max_mps']:9.4f} m/s at t = "
            f"{s['speed_error_max_at_s']:g} s")
    if "wheel_out_J" in s:
        row("energy at the tyres, traction", _kwh(s["wheel_out_J"]))
        row("energy at the tyres, braking", _kwh(s["wheel_in_J"]))
    if "regen_of_braking" in s:
        row("energy back / braking at tyres", f"{100 * s['regen_of_braking']:9.2f} %")
    if "road_J" in s:
        row("road loads (drag, rolling)", _kwh(s["road_J"]))
    if "kinetic_change_J" in s:
        row("kinetic energy change", _kwh(s["kinetic_change_J"]))
    if "losses_J" in s:
        lines.append("  losses")
        out = s.get("battery_out_J", 0.0)
        for name, e in s["losses_J"].items():
            share = f"  ({100 * e / out:6.2f} % of battery out)" if out > 0 else ""
            lines.append(f"    {name:<30} {_kwh(e)}{share}")
    if "balance_residual_J" in s:
        row("energy balance residual", f"{s['balance_residual_J'] / 3600:9.3f} Wh "
            f"({100 * s['balance_residual_rel']:.4f} % of battery out)")
    for what, how in s.get("sources", {}).items():
        row(f"{what} energies", how)
    if s.get("metrics"):  # the net's .metric lines (eleves_cir/analyses/metrics.py)
        lines.append("  metrics")
        units = s.get("metric_units", {})
        for name, v in s["metrics"].items():
            u = units.get(name)
            lines.append(f"    {name:<30} {v:.6g}" + (f" {u}" if u else ""))
    return "\n".join(lines)
