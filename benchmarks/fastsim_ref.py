"""FASTSim reference for the UDDS case: NREL's fastsim (PyPI, Rust core) on a car of the same road load.

    python benchmarks/fastsim_ref.py                 # prints a table (nothing to do without fastsim)
    python benchmarks/fastsim_ref.py --json out.json

``run_fastsim()`` returns ``None``, and prints nothing, when ``fastsim`` cannot be imported. With
fastsim installed (``pip install fastsim==3.1.0``, docs/fastsim.md) it builds a battery electric
vehicle from fastsim's bundled ``2022_Renault_Zoe_ZE50_R135.yaml`` with the road-load and
drivetrain parameters of ``netlists/ev_udds.cir`` put in, runs it on the UDDS speed trace of
``netlists/cycles/udds.csv`` (the project's own table, turned into a fastsim ``Cycle``), and
returns its run time and energies.

What is taken from the netlist (read from ``netlists/ev_udds.cir`` when it is there, else the
defaults below) and where it goes in fastsim:

    M          -> mass_kilograms (vehicle level, set explicitly; every component mass set to None)
    Cd, Af     -> chassis.drag_coef, chassis.frontal_area_square_meters
    Crr        -> chassis.wheel_rr_coef
    Rw         -> chassis.wheel_radius_meters
    4·Jw+N²·Jm -> chassis.wheel_inertia_kilogram_square_meters × num_wheels (4): the wheels and
                  the rotor reflected through the gear, as the netlist lumps them in one wheel
    Pmax       -> pt_type.BEV.em.pwr_out_max_watts
    eta_gear   -> pt_type.BEV.transmission.eff_interp (constant)
    ns·Q·OCV   -> pt_type.BEV.res.energy_capacity_joules (ns·Q times the mean of the OCV table)
    soc0       -> pt_type.BEV.res.state.soc (kept because the run uses ``run_once``, see below)
    (no aux)   -> pwr_aux_base_watts = 0 (the Zoe file has 250 W), no cabin, no HVAC

fastsim's own, unchanged: the motor efficiency curve (efficiency against the fraction of peak
power, 0.84 .. 0.95; measured in this run: driving steps follow it, every regenerating step runs
at 0.84, its value at zero power), the battery's constant efficiency (0.9849 each way), the
battery power limit (1 MW), min/max soc, its regeneration (measured: pwr_brake_watts is 0 at
every step, so all braking power at the wheels goes through the motor down to standstill, with
no fade-out at low speed and no friction braking), g = 9.8 m/s², ρ = 1.2 kg/m³, 1 s steps of
the cycle with the speeds averaged over each step for drag and rolling resistance.

``SimDrive.run()`` (= the deprecated ``walk()``) first resets the battery to its ``max_soc``
(0.98); ``run_once()`` (= ``walk_once()``) keeps the soc that was set. Both give the same energies
for this battery (its efficiency does not depend on soc); ``run_once`` is used so that the soc
starts at the netlist's soc0.

Energies: "battery" is fastsim's ``res.pwr_out_chemical_watts`` (discharge positive), the energy
of the cells before the battery's own loss, like the netlist's E_batt_out/E_batt_in (the EMF's
voc·I). ``wh_per_km`` is its net integral (out less back) over the distance. The terminal
(``pwr_out_electrical_watts``) figures are reported as well. Each power is fastsim's value of a
1 s step, integrated as fastsim does (power × dt).
"""

from __future__ import annotations

import argparse
import json
import math
import re
import sys
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent
ROOT = HERE.parent
NETLIST = ROOT / "netlists" / "ev_udds.cir"
UDDS_CSV = ROOT / "netlists" / "cycles" / "udds.csv"
BASE_VEHICLE = "2022_Renault_Zoe_ZE50_R135.yaml"

# the values of netlists/ev_udds.cir, used when the netlist cannot be read
DEFAULTS = {
    "M": 1600.0, "Cd": 0.29, "Af": 2.2, "Crr": 0.009, "Rw": 0.3, "Jw": 0.9, "g": 9.81,
    "N": 9.0, "eta_gear": 0.97, "Jm": 0.05, "Tmax": 240.0, "Pmax": 80e3,
    "ns": 96.0, "Q": 171.4, "R0": 0.08, "soc0": 0.9, "v_on": 3.0, "v_off": 1.5,
    "ocv": [(0, 3.0), (0.05, 3.3), (0.1, 3.42), (0.2, 3.53), (0.3, 3.6), (0.4, 3.65),
            (0.5, 3.7), (0.6, 3.77), (0.7, 3.86), (0.8, 3.95), (0.9, 4.05), (1, 4.15)],
}

_SUFFIX = {"T": 1e12, "G": 1e9, "meg": 1e6, "k": 1e3, "m": 1e-3, "u": 1e-6, "n": 1e-9, "p": 1e-12}
_NUM = re.compile(r"^([-+]?(?:\d+\.?\d*|\.\d+)(?:[eE][-+]?\d+)?)(meg|[TGkmunp])?$")


def _number(text: str) -> float | None:
    m = _NUM.match(text.strip())
    if not m:
        return None
    return float(m.group(1)) * _SUFFIX.get(m.group(2) or "", 1.0)


def read_netlist_params(path: Path = NETLIST) -> dict:
    """The numeric ``.param`` values and the ``ocv`` table of ev_udds.cir (plain numbers only)."""
    params: dict = {}
    lines: list[str] = []
    for raw in path.read_text().splitlines():
        if raw.startswith("+") and lines:
            lines[-1] += " " + raw[1:]
        else:
            lines.append(raw)
    for line in lines:
        m = re.match(r"^\.param\s+(\w+)\s*=\s*(\S+)", line)
        if m:
            value = _number(m.group(2))
            if value is not None:
                params[m.group(1)] = value
            continue
        m = re.match(r"^\.table\s+ocv\s+(.*)$", line)
        if m:
            pairs = re.findall(r"\(\s*([^,()]+?)\s*,\s*([^,()]+?)\s*\)", m.group(1))
            params["ocv"] = [(float(a), float(b)) for a, b in pairs]
    return params


def project_params() -> tuple[dict, str]:
    """Parameters of the project's car: the netlist's values over the defaults."""
    p = dict(DEFAULTS)
    source = "defaults in benchmarks/fastsim_ref.py (netlists/ev_udds.cir not found)"
    if NETLIST.exists():
        p.update(read_netlist_params(NETLIST))
        source = "netlists/ev_udds.cir"
    ocv = p["ocv"]
    mean_ocv = sum((s1 - s0) * (v0 + v1) / 2 for (s0, v0), (s1, v1) in zip(ocv, ocv[1:]))
    mean_ocv /= ocv[-1][0] - ocv[0][0]
    p["ocv_mean"] = mean_ocv
    p["E_pack_J"] = p["ns"] * p["Q"] * 3600.0 * mean_ocv
    p["J"] = 4 * p["Jw"] + p["N"] ** 2 * p["Jm"]
    return p, source


def _read_cycle_csv(path: Path) -> tuple[list[float], list[float]]:
    t: list[float] = []
    v: list[float] = []
    with open(path) as f:
        header = f.readline().strip().split(",")
        it, iv = header.index("time_s"), header.index("speed_mps")
        for line in f:
            if line.strip():
                cols = line.split(",")
                t.append(float(cols[it]))
                v.append(float(cols[iv]))
    return t, v


def _trapz(y: list[float], x: list[float]) -> float:
    return sum((x[i] - x[i - 1]) * (y[i] + y[i - 1]) / 2 for i in range(1, len(x)))


def build_vehicle(fsim, p: dict):
    """fastsim Vehicle: the bundled Zoe with the project's parameters put in."""
    d = fsim.Vehicle.from_resource(BASE_VEHICLE).to_dict()
    d["name"] = "eleves_cir netlists/ev_udds.cir (on fastsim's 2022 Renault Zoe ZE50 R135)"
    d["mass_kilograms"] = p["M"]
    d["pwr_aux_base_watts"] = 0.0
    d["cabin"] = "None"
    d["hvac"] = "None"
    ch = d["chassis"]
    ch["drag_coef"] = p["Cd"]
    ch["frontal_area_square_meters"] = p["Af"]
    ch["wheel_rr_coef"] = p["Crr"]
    ch["wheel_radius_meters"] = p["Rw"]
    ch["tire_code"] = None
    ch["wheel_inertia_kilogram_square_meters"] = p["J"] / ch["num_wheels"]
    # no component masses: the vehicle's mass_kilograms is then the mass fastsim uses
    for key in ("mass_kilograms", "glider_mass_kilograms", "cargo_mass_kilograms"):
        ch[key] = None
    bev = d["pt_type"]["BEV"]
    bev["mass_kilograms"] = None
    bev["em"]["pwr_out_max_watts"] = p["Pmax"]
    bev["em"]["mass_kilograms"] = None
    bev["em"]["specific_pwr_watts_per_kilogram"] = None
    bev["res"]["energy_capacity_joules"] = p["E_pack_J"]
    bev["res"]["mass_kilograms"] = None
    bev["res"]["specific_energy_joules_per_kilogram"] = None
    bev["res"]["state"]["soc"] = p["soc0"]
    bev["transmission"]["eff_interp"] = p["eta_gear"]
    bev["transmission"]["mass_kilograms"] = None
    return fsim.Vehicle.from_dict(d)


def _mapping(p: dict, veh: dict) -> list[tuple[str, str, object]]:
    bev = veh["pt_type"]["BEV"]
    ch = veh["chassis"]
    nw = ch["num_wheels"]
    return [
        (f"M = {p['M']:g} kg", "mass_kilograms", veh["mass_kilograms"]),
        (f"Cd = {p['Cd']:g}", "chassis.drag_coef", ch["drag_coef"]),
        (f"Af = {p['Af']:g} m^2", "chassis.frontal_area_square_meters", ch["frontal_area_square_meters"]),
        (f"Crr = {p['Crr']:g}", "chassis.wheel_rr_coef", ch["wheel_rr_coef"]),
        (f"Rw = {p['Rw']:g} m", "chassis.wheel_radius_meters", ch["wheel_radius_meters"]),
        (f"J = 4*Jw + N^2*Jm = {p['J']:g} kg*m^2",
         f"chassis.wheel_inertia_kilogram_square_meters (x num_wheels {nw})",
         ch["wheel_inertia_kilogram_square_meters"]),
        (f"Pmax = {p['Pmax']:g} W", "pt_type.BEV.em.pwr_out_max_watts", bev["em"]["pwr_out_max_watts"]),
        (f"eta_gear = {p['eta_gear']:g}", "pt_type.BEV.transmission.eff_interp",
         bev["transmission"]["eff_interp"]),
        (f"ns*Q*mean(ocv) = {p['E_pack_J'] / 3.6e6:.4g} kWh", "pt_type.BEV.res.energy_capacity_joules",
         bev["res"]["energy_capacity_joules"]),
        (f"soc0 = {p['soc0']:g}", "pt_type.BEV.res.state.soc", bev["res"]["state"]["soc"]),
        ("no auxiliaries", "pwr_aux_base_watts", veh["pwr_aux_base_watts"]),
    ]


def run_fastsim(cycle_csv: Path | None = None, *, bundled_cycle: bool = False) -> dict | None:
    """Run fastsim on the project's car and a cycle; None (and no output) without fastsim.

    ``cycle_csv``: a ``time_s,speed_mps`` table; default ``netlists/cycles/udds.csv``, or
    fastsim's bundled ``udds.csv`` when that file is absent or ``bundled_cycle`` is true.
    """
    already = "fastsim" in sys.modules
    t_import = time.perf_counter()
    try:
        import fastsim as fsim
    except Exception:  # not installed, or a broken install: no reference
        return None
    import_s = None if already else time.perf_counter() - t_import

    t_setup0 = time.perf_counter()
    p, param_source = project_params()
    veh = build_vehicle(fsim, p)

    bundled = fsim.Cycle.from_resource("udds.csv").to_dict()
    b_t, b_v = bundled["time_seconds"], bundled["speed_meters_per_second"]
    if cycle_csv is None and UDDS_CSV.exists() and not bundled_cycle:
        cycle_csv = UDDS_CSV
    if cycle_csv is not None and not bundled_cycle:
        cycle_csv = Path(cycle_csv)
        c_t, c_v = _read_cycle_csv(cycle_csv)
        cyc = fsim.Cycle.from_dict({"name": cycle_csv.stem, "time_seconds": c_t,
                                    "speed_meters_per_second": c_v})
        cycle_source = f"{cycle_csv} (time_s, speed_mps) as a fastsim Cycle built with Cycle.from_dict"
    else:
        c_t, c_v = b_t, b_v
        cyc = fsim.Cycle.from_resource("udds.csv")
        cycle_source = "fastsim's bundled udds.csv (Cycle.from_resource)"
    sd = fsim.SimDrive(veh, cyc)
    setup_s = time.perf_counter() - t_setup0
    veh_in = veh.to_dict()

    t0 = time.perf_counter()
    sd.run_once()
    walk_s = time.perf_counter() - t0

    # repeats of the same run on fresh SimDrives (the first call can include one-off costs)
    repeats = []
    for _ in range(5):
        sdr = fsim.SimDrive(veh, cyc)
        t1 = time.perf_counter()
        sdr.run_once()
        repeats.append(time.perf_counter() - t1)

    t2 = time.perf_counter()
    out = sd.to_dict()
    extract_s = time.perf_counter() - t2

    # run() (the deprecated walk()) resets the soc to max_soc first: same energies, other soc
    sdw = fsim.SimDrive(veh, cyc)
    t3 = time.perf_counter()
    sdw.run()
    run_s = time.perf_counter() - t3
    run_res = sdw.to_dict()["veh"]["pt_type"]["BEV"]["res"]
    run_net_wh = run_res["state"]["energy_out_chemical_joules"] / 3600.0
    run_soc_start = run_res["history"]["soc"][0]

    v = out["veh"]
    vh = v["history"]
    bev = v["pt_type"]["BEV"]
    rh = bev["res"]["history"]
    time_s = vh["time_seconds"]
    dt = [0.0] + [time_s[i] - time_s[i - 1] for i in range(1, len(time_s))]

    def pos(key_hist, key):
        return sum(max(x, 0.0) * h for x, h in zip(key_hist[key], dt))

    def neg(key_hist, key):
        return sum(max(-x, 0.0) * h for x, h in zip(key_hist[key], dt))

    dist_m = v["state"]["dist_meters"]
    km = dist_m / 1000.0
    chem_out = pos(rh, "pwr_out_chemical_watts")
    chem_in = neg(rh, "pwr_out_chemical_watts")
    elec_out = pos(rh, "pwr_out_electrical_watts")
    elec_in = neg(rh, "pwr_out_electrical_watts")
    # power at the tyres on the translating mass (drag + rolling + M*a), as the netlist's Ft*v,
    # and fastsim's pwr_tractive, which also holds the wheels' (and here the rotor's) inertia
    p_tyre = [a + b + c + e for a, b, c, e in zip(vh["pwr_accel_watts"], vh["pwr_drag_watts"],
                                                  vh["pwr_rr_watts"], vh["pwr_ascent_watts"])]
    tyre_out = sum(max(x, 0.0) * h for x, h in zip(p_tyre, dt))
    tyre_in = sum(max(-x, 0.0) * h for x, h in zip(p_tyre, dt))
    tract_out = pos(vh, "pwr_tractive_watts")
    tract_in = neg(vh, "pwr_tractive_watts")
    st = v["state"]
    # the mass fastsim used, back from its acceleration power: m = P_accel·2·dt/(v² - v_prev²)
    spd = vh["speed_ach_meters_per_second"]
    masses = [vh["pwr_accel_watts"][i] * 2 * dt[i] / (spd[i] ** 2 - spd[i - 1] ** 2)
              for i in range(1, len(spd)) if abs(spd[i] ** 2 - spd[i - 1] ** 2) > 1.0]
    mass_from_accel = sum(masses) / len(masses) if masses else math.nan
    em = bev["em"]["state"]
    tr = bev["transmission"]["state"]
    res = bev["res"]["state"]

    result = {
        "version": fsim.__version__,
        "base_vehicle": BASE_VEHICLE,
        "params_from": param_source,
        "cycle": cycle_source,
        "cycle_points": len(c_t),
        "cycle_duration_s": c_t[-1] - c_t[0],
        "cycle_distance_km": _trapz(c_v, c_t) / 1000.0,
        "bundled_udds_duration_s": b_t[-1] - b_t[0],
        "bundled_udds_distance_km": _trapz(b_v, b_t) / 1000.0,
        "bundled_udds_max_speed_diff_mps": (max(abs(a - b) for a, b in zip(c_v, b_v))
                                            if len(c_v) == len(b_v) else None),
        "import_time_s": import_s,
        "setup_time_s": setup_s,
        "wall_time_s": walk_s,
        "wall_time_best_of_5_s": min(repeats),
        "extract_time_s": extract_s,
        "run_method": "SimDrive.run_once()",
        "run_time_s": run_s,
        "run_soc_start": run_soc_start,
        "run_energy_net_wh": run_net_wh,
        "trace_met": bool(st["cyc_met_overall"]),
        "distance_km": km,
        "mass_kg": st["mass_kilograms"],
        "mass_from_accel_kg": mass_from_accel,
        "soc_start": rh["soc"][0],
        "soc_end": rh["soc"][-1],
        "energy_out_wh": chem_out / 3600.0,
        "energy_regen_wh": chem_in / 3600.0,
        "energy_net_wh": (chem_out - chem_in) / 3600.0,
        "wh_per_km": (chem_out - chem_in) / 3600.0 / km,
        "terminal_energy_out_wh": elec_out / 3600.0,
        "terminal_energy_regen_wh": elec_in / 3600.0,
        "terminal_wh_per_km": (elec_out - elec_in) / 3600.0 / km,
        "wheel_energy_out_wh": tyre_out / 3600.0,
        "wheel_energy_in_wh": tyre_in / 3600.0,
        "wheel_wh_per_km": tyre_out / 3600.0 / km,
        "tractive_energy_out_wh": tract_out / 3600.0,
        "tractive_energy_in_wh": tract_in / 3600.0,
        "tractive_wh_per_km": tract_out / 3600.0 / km,
        "road_load_wh": (st["energy_drag_joules"] + st["energy_rr_joules"]) / 3600.0,
        "drag_wh": st["energy_drag_joules"] / 3600.0,
        "rolling_wh": st["energy_rr_joules"] / 3600.0,
        "friction_brake_wh": sum(abs(x) * h for x, h in zip(vh["pwr_brake_watts"], dt)) / 3600.0,
        "loss_motor_wh": em["energy_loss_joules"] / 3600.0,
        "loss_transmission_wh": tr["energy_loss_joules"] / 3600.0,
        "loss_battery_wh": res["energy_loss_joules"] / 3600.0,
        "aux_wh": st["energy_aux_joules"] / 3600.0,
        "mapping": _mapping(p, veh_in),
        "notes": [
            "wh_per_km: net chemical battery energy (fastsim res.pwr_out_chemical_watts integrated, "
            "out less back) per km, the counterpart of the netlist's E_batt_out - E_batt_in (voc*I)",
            "terminal_*: the same at the battery terminals (res.pwr_out_electrical_watts)",
            "wheel_*: max(P_accel + P_drag + P_rr, 0) integrated, the tyre power on the "
            "translating mass, the counterpart of the netlist's E_wheel_out (Ft*v); tractive_* is "
            "fastsim's pwr_tractive, which adds the rotating inertia (wheels + rotor)",
            "fastsim's own: motor efficiency vs fraction of peak power (0.84..0.95 driving, 0.84 "
            "at every regenerating step), battery constant efficiency 0.9849, regeneration of all "
            "braking power down to standstill (pwr_brake_watts = 0: no fade-out, no friction "
            "braking), g = 9.8, 1 s steps",
            "run with SimDrive.run_once() (run()/walk() resets the soc to max_soc first)",
        ],
    }
    return result


def _constant_motor_efficiency(d: dict, eff: float) -> None:
    """Replace the motor's efficiency curve of a vehicle dict by a constant (both directions)."""
    em = d["pt_type"]["BEV"]["em"]
    ach, mx = em["eff_interp_achieved"]["data"], em["eff_interp_at_max_input"]["data"]
    ach["values"]["data"] = [eff] * len(ach["values"]["data"])
    # the curve at maximum input is on the input power fraction, output fraction / efficiency
    mx["grid"][0]["data"] = [x / eff for x in ach["grid"][0]["data"]]
    mx["values"]["data"] = [eff] * len(mx["values"]["data"])


def sensitivity() -> list[tuple[str, float, float]] | None:
    """Wh/km (net chemical) and motor loss [Wh] on fastsim's UDDS for a few variants of the car."""
    try:
        import fastsim as fsim
    except Exception:
        return None
    p, _ = project_params()
    cyc = fsim.Cycle.from_resource("udds.csv")
    variants: list[tuple[str, dict]] = [
        ("as run_fastsim (fastsim's motor curve)", build_vehicle(fsim, p).to_dict()),
    ]
    for eff in (0.95, 0.97):
        d = build_vehicle(fsim, p).to_dict()
        _constant_motor_efficiency(d, eff)
        variants.append((f"motor efficiency constant {eff:g}", d))
    d = build_vehicle(fsim, p).to_dict()
    d["pwr_aux_base_watts"] = 250.0
    variants.append(("with the Zoe file's 250 W auxiliaries", d))
    d = build_vehicle(fsim, p).to_dict()
    d["pt_type"]["BEV"]["transmission"]["eff_interp"] = 0.92
    variants.append(("with the Zoe file's gear efficiency 0.92", d))
    rows = []
    for label, d in variants:
        sd = fsim.SimDrive(fsim.Vehicle.from_dict(d), cyc)
        sd.run_once()
        v = sd.to_dict()["veh"]
        km = v["state"]["dist_meters"] / 1000.0
        net = v["pt_type"]["BEV"]["res"]["state"]["energy_out_chemical_joules"] / 3600.0
        rows.append((label, net / km, v["pt_type"]["BEV"]["em"]["state"]["energy_loss_joules"] / 3600.0))
    return rows


def _table(r: dict) -> str:
    imp = r["import_time_s"]
    rows = [
        ("fastsim version", r["version"]),
        ("base vehicle", r["base_vehicle"]),
        ("parameters from", r["params_from"]),
        ("cycle", r["cycle"]),
        ("cycle duration / distance", f"{r['cycle_duration_s']:.0f} s / {r['cycle_distance_km']:.4f} km"),
        ("bundled udds duration / distance",
         f"{r['bundled_udds_duration_s']:.0f} s / {r['bundled_udds_distance_km']:.4f} km"),
        ("max |speed diff| vs bundled", f"{r['bundled_udds_max_speed_diff_mps']} m/s"),
        ("import fastsim", f"{imp:.3f} s" if imp is not None else "(already imported)"),
        ("setup (vehicle, cycle, SimDrive)", f"{r['setup_time_s']:.4f} s"),
        ("run_once (the walk)", f"{r['wall_time_s']:.4f} s (best of 5: {r['wall_time_best_of_5_s']:.4f} s)"),
        ("run() instead (resets soc)", f"{r['run_time_s']:.4f} s, soc from {r['run_soc_start']:.2f}, "
         f"net {r['run_energy_net_wh']:.1f} Wh"),
        ("trace met", r["trace_met"]),
        ("mass used / from P_accel", f"{r['mass_kg']:.1f} kg / {r['mass_from_accel_kg']:.2f} kg"),
        ("distance", f"{r['distance_km']:.4f} km"),
        ("battery (chemical) out / back", f"{r['energy_out_wh']:.1f} / {r['energy_regen_wh']:.1f} Wh"),
        ("battery (chemical) net", f"{r['energy_net_wh']:.1f} Wh = {r['wh_per_km']:.2f} Wh/km"),
        ("battery terminals net", f"{r['terminal_wh_per_km']:.2f} Wh/km"),
        ("soc", f"{r['soc_start']:.4f} -> {r['soc_end']:.4f}"),
        ("tyres, traction / braking", f"{r['wheel_energy_out_wh']:.1f} / {r['wheel_energy_in_wh']:.1f} Wh "
         f"({r['wheel_wh_per_km']:.2f} Wh/km)"),
        ("pwr_tractive +/- (with inertia)",
         f"{r['tractive_energy_out_wh']:.1f} / {r['tractive_energy_in_wh']:.1f} Wh"),
        ("road loads (drag + rolling)",
         f"{r['road_load_wh']:.1f} Wh ({r['drag_wh']:.1f} + {r['rolling_wh']:.1f})"),
        ("losses motor / gear / battery",
         f"{r['loss_motor_wh']:.1f} / {r['loss_transmission_wh']:.1f} / {r['loss_battery_wh']:.1f} Wh"),
        ("friction brakes / aux", f"{r['friction_brake_wh']:.1f} / {r['aux_wh']:.1f} Wh"),
    ]
    w = max(len(a) for a, _ in rows)
    lines = [f"{a:<{w}}  {b}" for a, b in rows]
    lines.append("")
    lines.append("parameter mapping (ours -> fastsim field = value):")
    for ours, field_name, value in r["mapping"]:
        lines.append(f"  {ours:<34} -> {field_name} = {value}")
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--cycle", type=Path, default=None, help="time_s,speed_mps csv (default: UDDS)")
    ap.add_argument("--bundled-cycle", action="store_true", help="fastsim's own udds.csv")
    ap.add_argument("--sensitivity", action="store_true", help="also a few variants of the car")
    ap.add_argument("--json", type=Path, default=None, help="write the result as JSON")
    args = ap.parse_args(argv)
    r = run_fastsim(args.cycle, bundled_cycle=args.bundled_cycle)
    if r is None:
        print("fastsim is not installed: no reference (pip install fastsim==3.1.0, docs/fastsim.md)")
        return 0
    print(_table(r))
    if args.sensitivity:
        print("\nvariants on fastsim's bundled UDDS (net chemical Wh/km, motor loss):")
        for label, whkm, loss in sensitivity() or []:
            print(f"  {label:<42} {whkm:6.2f} Wh/km   motor loss {loss:6.1f} Wh")
    if args.json:
        args.json.write_text(json.dumps(r, indent=2, default=str))
    return 0


if __name__ == "__main__":
    sys.exit(main())
