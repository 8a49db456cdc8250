"""The configuration builder (``elevesc new``): writes a readable, commented netlist of a whole
vehicle from the component library, as ELEVES's graphical interface chose a configuration, a
motorisation and an energy supply (ELEVES 2007, section 2).

Choices:

- configuration (the paper's three): ``integral`` (every wheel is driven: four motors),
  ``traction`` (the front wheels: two motors), ``propulsion`` (the rear wheels: two motors).
  Each driven wheel has its own motor, drive and reduction gear (the paper's motorised wheels);
  every wheel has a friction brake.
- motor: ``pmsm`` (pmsm_dq with the field-oriented inverter_foc), ``dc`` (dc_motor on a
  current-controlled chopper_ic), ``induction`` (induction_dq with indirect rotor-flux
  orientation, im_foc_reference, and inverter_foc).
- supply: ``battery`` (battery_rint), ``fuel_cell`` (a stack straight on the bus; it cannot take
  charge back, so braking is by friction only), ``ultracapacitor``, ``fuel_cell+ultracapacitor``
  (the ultracapacitor on the bus, the stack behind a boost converter that holds the bus voltage).
- body: ``planar`` (vehicle_planar: longitudinal, lateral and yaw motion, steering held at 0)
  or ``longitudinal`` (vehicle_longitudinal).

The netlist has every parameter in one section at its top; the motors' ratings are given for the
whole vehicle and shared among the motors in parameter expressions.  A driver follows a short
speed profile (replace the table by a cycle file, netlists/cycles/).  Its outputs follow the
convention of :mod:`eleves_cir.results.summary`, so ``elevesc run FILE --summary`` reports the energy.

The text is assembled from fixed templates; nothing is evaluated.
"""

from __future__ import annotations

from dataclasses import dataclass, field

from .. import __version__
from ..errors import UsageError

CONFIGS = ("integral", "traction", "propulsion")
MOTORS = ("pmsm", "dc", "induction")
SUPPLIES = ("battery", "fuel_cell", "ultracapacitor", "fuel_cell+ultracapacitor")
BODIES = ("planar", "longitudinal")

# Wheel numbering of the paper (spec closure A2): 1 front right, 2 rear right, 3 front left,
# 4 rear left.
WHEELS = (1, 2, 3, 4)
FRONT = (1, 3)
DRIVEN = {"integral": (1, 2, 3, 4), "traction": (1, 3), "propulsion": (2, 4)}
CONFIG_TEXT = {
    "integral": "integral traction: all four wheels are motorised",
    "traction": "traction: the front wheels (1 and 3) are driven",
    "propulsion": "propulsion: the rear wheels (2 and 4) propel the vehicle",
}
MOTOR_TEXT = {
    "pmsm": "permanent-magnet synchronous motors (pmsm_dq) on field-oriented inverters "
            "(inverter_foc, pmsm_foc_reference)",
    "dc": "DC motors (dc_motor) on current-controlled four-quadrant choppers (chopper_ic)",
    "induction": "induction motors in the rotor-flux frame (induction_dq) on field-oriented "
                 "inverters (inverter_foc, im_foc_reference)",
}
SUPPLY_TEXT = {
    "battery": "a battery (battery_rint)",
    "fuel_cell": "a PEM fuel cell stack on the bus (fuel_cell); no regenerative braking",
    "ultracapacitor": "an ultracapacitor bank (ultracapacitor)",
    "fuel_cell+ultracapacitor": "an ultracapacitor bank on the bus, recharged by a fuel cell stack "
                                "through a boost converter (fuel_cell, dcdc_avg)",
}
BODY_TEXT = {
    "planar": "planar body (vehicle_planar), steering held at 0",
    "longitudinal": "longitudinal body (vehicle_longitudinal)",
}


@dataclass
class _Text:
    """The netlist being written, by section."""

    head: list[str] = field(default_factory=list)
    params: list[str] = field(default_factory=list)
    body: list[str] = field(default_factory=list)
    meters: list[str] = field(default_factory=list)
    rates: list[str] = field(default_factory=list)
    outputs: list[str] = field(default_factory=list)

    def section(self, title: str) -> None:
        self.params.append("")
        self.params.append(f"* --- {title} " + "-" * max(3, 92 - len(title)))

    def param(self, name: str, value: str, unit: str, doc: str) -> None:
        self.params.append(f".param {name} = {value} [{unit}] \"{doc}\"")

    def comment(self, text: str, where: list[str] | None = None) -> None:
        (self.params if where is None else where).append(f"* {text}")

    def part(self, title: str) -> None:
        self.body.append("")
        self.body.append(f"* {title}")

    def line(self, text: str) -> None:
        self.body.append(text)

    def meter(self, state: str, doc: str, rate: str) -> None:
        self.meters.append(f".state {state} = 0 [J] \"{doc}\"")
        self.rates.append(f"der({state}) = {rate}")

    def output(self, name: str, expr: str) -> None:
        self.outputs.append(f".output {name} = {expr}")


def check_choice(what: str, value: str, allowed: tuple[str, ...]) -> None:
    if value not in allowed:
        from ..errors import did_you_mean
        raise UsageError(f"--{what} {value}: choose one of {', '.join(allowed)}",
                         hint=did_you_mean(value, allowed))


def build_netlist(name: str, config: str = "traction", motor: str = "pmsm",
                  supply: str = "battery", body: str = "longitudinal") -> str:
    """The text of a vehicle netlist for the given choices (see the module's documentation).

    ``name`` is the file name written in the header comment.
    """
    check_choice("config", config, CONFIGS)
    check_choice("motor", motor, MOTORS)
    check_choice("supply", supply, SUPPLIES)
    check_choice("body", body, BODIES)
    driven = DRIVEN[config]
    nm = len(driven)
    T = _Text()
    _header(T, name, config, motor, supply, body)
    _vehicle_params(T, body)
    _drivetrain_params(T, nm)
    _motor_params(T, motor)
    _supply_params(T, supply)
    _driver_params(T, supply)
    _supply(T, supply)
    for k in driven:
        _drive(T, motor, k)
    _wheels_and_body(T, body, driven, motor)
    _driver(T, body, nm)
    return _assemble(T)


def _header(T: _Text, name, config, motor, supply, body) -> None:
    T.head += [
        f"* {name}: an electric vehicle written by `elevesc new` (eleves-cir {__version__})",
        f"*   elevesc new {name} --config {config} --motor {motor} --supply {supply} --body {body}",
        "*",
        f"*   configuration  {CONFIG_TEXT[config]}",
        f"*   motors         {MOTOR_TEXT[motor]}",
        f"*   supply         {SUPPLY_TEXT[supply]}",
        f"*   body           {BODY_TEXT[body]}",
        "*",
        "* A driver (controls.cir) follows the speed profile 'cycle' with a force request;",
        "* brake_blend (drivetrain.cir) turns it into the motors' torque command and the friction",
        "* brakes' command, regenerating first.  Wheel numbering (ELEVES 2007): 1 front right,",
        "* 2 rear right, 3 front left, 4 rear left; each driven wheel has its own motor, drive and",
        "* reduction gear.  Every parameter is in the next section: change values there (or with",
        "* elevesc run --set NAME=VALUE).  Outputs follow eleves_cir/results/summary.py:",
        f"*   elevesc run {name} --summary",
        "* Component documentation: elevesc lib NAME.",
    ]
    T.head.append("")
    for inc in ("supplies.cir", "motors_ac.cir", "motor_dc.cir", "motor_map.cir", "drivetrain.cir",
                "converters.cir", "controls.cir", "signals.cir", "mechanics.cir", "vehicles.cir",
                "electrical.cir"):
        T.head.append(f'.include "{inc}"')


def _vehicle_params(T: _Text, body: str) -> None:
    T.section("vehicle")
    T.param("M", "1600", "kg", "vehicle mass")
    T.param("Cd", "0.29", "1", "aerodynamic drag coefficient")
    T.param("Af", "2.2", "m^2", "frontal area")
    T.param("Crr", "0.009", "1", "rolling resistance coefficient")
    T.param("Rw", "0.3", "m", "wheel radius")
    T.param("Jw", "0.9", "kg*m^2", "inertia of one wheel (tyre, rim, disc, half shaft)")
    T.param("g", "9.81", "m/s^2", "gravity")
    T.param("Fz", "M*g/4", "N", "normal load of one wheel (flat road, load shared equally)")
    if body == "planar":
        T.comment("planar body (the paper's Table 2 geometry)")
        T.param("Jv", "2630", "kg*m^2", "yaw moment of inertia")
        T.param("lf", "1.104", "m", "centre of gravity to front axle")
        T.param("lr", "1.421", "m", "centre of gravity to rear axle")
        T.param("Cf", "37407", "N/rad", "cornering stiffness of the front axle")
        T.param("Cr", "51918", "N/rad", "cornering stiffness of the rear axle")
        T.param("hcg", "0.5", "m", "height of the centre of gravity")
        T.param("d", "0.75", "m", "half track")
        T.param("delta", "0", "rad", "steering angle (front wheels), held")


def _drivetrain_params(T: _Text, nm: int) -> None:
    T.section("drivetrain")
    T.param("n_motors", str(nm), "1", "motors, one per driven wheel (set by --config: do not "
            "change alone)")
    T.param("N", "9", "1", "reduction gear ratio of each driven wheel, motor over wheel speed")
    T.param("eta_gear", "0.97", "1", "gear efficiency")
    T.param("P_total", "80k", "W", "peak power of all the motors together")
    T.param("T_total", "240", "N*m", "peak torque of all the motors together, at their shafts")
    T.param("Pmax", "P_total/n_motors", "W", "peak power of one motor")
    T.param("Tmax", "T_total/n_motors", "N*m", "peak torque of one motor")
    T.param("Jm", "0.05/n_motors", "kg*m^2", "rotor inertia of one motor")
    T.param("Jd", "Jw + N^2*Jm", "kg*m^2", "inertia turning with a driven wheel (rotor reflected)")
    T.param("Tbrake", "5000", "N*m", "friction brakes of the four wheels, torque at full command")
    T.param("wc", "1000", "rad/s", "bandwidth of the motors' current loops")


def _motor_params(T: _Text, motor: str) -> None:
    if motor == "pmsm":
        T.section("motors: non-salient PMSM; the impedances of one motor scale with n_motors")
        T.param("p", "1", "1", "pole pairs")
        T.param("K", "0.3", "V*s/rad", "EMF constant, phase peak volts per rad/s (psi_m = K/p)")
        T.param("Ls", "0.5m*n_motors", "H", "synchronous inductance (Ld = Lq)")
        T.param("Rs", "12m*n_motors", "ohm", "phase resistance")
        T.param("Imax", "600/n_motors", "A", "peak phase current")
        _inverter_params(T)
    elif motor == "dc":
        T.section("motors: DC, separately excited at constant field")
        T.param("Kdc", "0.3", "V*s/rad", "EMF and torque constant")
        T.param("Ra", "10m*n_motors", "ohm", "armature resistance")
        T.param("La", "0.3m*n_motors", "H", "armature inductance")
    else:
        T.section("motors: squirrel-cage induction; the impedances of one motor scale with n_motors")
        T.param("p", "1", "1", "pole pairs")
        T.param("Rs", "10m*n_motors", "ohm", "stator resistance")
        T.param("Rr", "8m*n_motors", "ohm", "rotor resistance, referred to the stator")
        T.param("Lls", "0.15m*n_motors", "H", "stator leakage inductance")
        T.param("Llr", "0.15m*n_motors", "H", "rotor leakage inductance")
        T.param("Lm", "6m*n_motors", "H", "magnetising inductance")
        T.param("idn", "100/n_motors", "A", "rated flux current (d axis)")
        T.param("wb", "280", "rad/s", "base speed: field weakening above it")
        T.param("sLs", "Lls + Lm - Lm^2/(Llr + Lm)", "H", "transient inductance sigma*Ls (for the "
                "current loops)")
        _inverter_params(T)


def _inverter_params(T: _Text) -> None:
    """The parameters of the AC motors' field-oriented inverters (inverter_foc): PMSM or
    induction."""
    T.param("Ron", "2m*n_motors", "ohm", "inverter, conduction resistance per phase")
    T.param("ksw", "0.004", "1", "inverter, switching losses per volt and ampere [W/(V*A)]")


def _supply_params(T: _Text, supply: str) -> None:
    if supply == "battery":
        T.section("battery: 96 cells in series, 171 Ah (350 V, 60 kWh)")
        T.param("ns", "96", "1", "cells in series")
        T.param("Q", "171.4", "Ah", "capacity")
        T.param("R0", "0.08", "ohm", "resistance of the pack")
        T.param("soc0", "0.9", "1", "initial state of charge")
        T.comment("open-circuit voltage of one cell [V] against the state of charge")
        T.params.append(".table ocv (0, 3.0) (0.05, 3.3) (0.1, 3.42) (0.2, 3.53) (0.3, 3.6) "
                        "(0.4, 3.65) (0.5, 3.7)")
        T.params.append("+          (0.6, 3.77) (0.7, 3.86) (0.8, 3.95) (0.9, 4.05) (1, 4.15)")
    if supply in ("ultracapacitor", "fuel_cell+ultracapacitor"):
        T.section("ultracapacitor bank")
        T.param("C_uc", "100" if supply == "ultracapacitor" else "30", "F", "capacitance")
        T.param("Rs_uc", "10m", "ohm", "equivalent series resistance")
        T.param("Rleak_uc", "10k", "ohm", "leakage resistance")
        T.param("V_uc", "390", "V", "initial voltage; soc = (vc/V_uc)^2, the stored energy "
                "relative to the start")
    if supply == "fuel_cell":
        T.section("fuel cell stack on the bus (Larminie-Dicks polarisation curve, about 50 kW)")
        T.param("N_fc", "400", "1", "cells in series")
        T.param("A_fc", "300", "1", "active area of one cell [cm^2]")
        T.comment("the stack feeds the bus through an L-C filter (L_f, C_bus), its current a state")
        T.param("L_f", "1m", "H", "filter inductance")
        T.param("C_bus", "2m", "F", "DC-link capacitor")
        T.param("R_bleed", "10k", "ohm", "bleed resistor of the DC link: keeps the stack in its "
                "forward region at rest")
        T.param("I_fc0", "10*0.00004*A_fc", "A", "initial stack current: ten times its exchange "
                "current (fuel_cell i0 = 4e-5 A/cm^2)")
        T.param("V_fc0", "N_fc*(1.031 - 0.03*log(5 + sqrt(26)))", "V", "initial bus voltage: the "
                "stack's at I_fc0 (fuel_cell E0 = 1.031 V, activation A*asinh(10/2), A = 0.03 V)")
    if supply == "fuel_cell+ultracapacitor":
        T.section("fuel cell stack behind a boost converter that holds the bus voltage")
        T.param("N_fc", "200", "1", "cells in series")
        T.param("A_fc", "300", "1", "active area of one cell [cm^2]")
        T.param("L_dc", "200u", "H", "boost converter inductance")
        T.param("RL_dc", "5m", "ohm", "boost converter inductor resistance")
        T.param("V_bus", "390", "V", "bus voltage the fuel cell holds")
        T.param("I_fc", "250", "A", "largest fuel cell current")
        T.param("I_fc0", "1", "A", "smallest fuel cell current (idling: keeps the stack in its "
                "forward region)")
        T.param("kp_bus", "10", "A/V", "bus voltage controller, proportional gain")
        T.param("ki_bus", "2", "A/(V*s)", "bus voltage controller, integral gain")


def _driver_params(T: _Text, supply: str) -> None:
    T.section("driver, braking and the speed profile")
    T.param("kp_drv", "10k", "N*s/m", "driver, proportional gain (N per m/s of speed error)")
    T.param("ki_drv", "2k", "N/m", "driver, integral gain")
    T.param("v_on", "3", "m/s", "regeneration full above this speed")
    T.param("v_off", "1.5", "m/s", "no regeneration below this speed (friction brakes stop the car)")
    T.param("regen", "0" if supply == "fuel_cell" else "1", "1",
            "1: regenerative braking; 0: friction only" +
            (" (a fuel cell takes no charge back)" if supply == "fuel_cell" else ""))
    T.comment("the speed the driver follows, time [s] -> speed [m/s]; for a standard cycle use e.g.")
    T.comment('  .table cycle file="udds.csv" x=time_s y=speed_mps   (netlists/cycles/)')
    T.params.append(".table cycle (0, 0) (8, 12) (15, 12) (23, 0) (25, 0)")


def _supply(T: _Text, supply: str) -> None:
    T.part("supply and DC bus (bus, gnd); vbus is the measured bus voltage")
    T.line("G0 gnd ground")
    T.line("VS bus gnd vbus voltage_sensor")
    if supply == "battery":
        T.line("BAT bus gnd battery_rint ocv=ocv ns=ns Q=Q R0=R0 soc0=soc0")
        T.meter("e_so", "energy out of the battery (its EMF)", "max(BAT.voc*BAT.I, 0)")
        T.meter("e_si", "energy back into the battery", "max(-BAT.voc*BAT.I, 0)")
        T.meter("e_lsup", "battery resistance", "R0*BAT.I^2")
        T.output("soc", "BAT.soc")
        T.output("P_batt", "BAT.voc*BAT.I")
        T.output("E_loss_battery", "e_lsup")
    elif supply == "ultracapacitor":
        _ultracapacitor_bank(T, "(-UC.vc*UC.p.i + UC.vc^2/Rleak_uc)",
                             "energy out of the capacitance")
    elif supply == "fuel_cell":
        T.line("FC fcp gnd fuel_cell N=N_fc Acell=A_fc")
        T.line("LF fcp bus inductor L=L_f i0=I_fc0")
        T.line("CB bus gnd capacitor C=C_bus v0=V_fc0")
        T.line("RB bus gnd resistor R=R_bleed")
        T.meter("e_lsup", "bleed resistor", "(bus.v - gnd.v)^2/R_bleed")
        T.output("E_loss_bleed", "e_lsup")
        T.meter("e_so", "electrical energy out of the stack", "max(FC.I*(fcp.v - gnd.v), 0)")
        T.meter("e_si", "energy back into the stack (none: it blocks)",
                "max(-FC.I*(fcp.v - gnd.v), 0)")
        T.output("P_batt", "FC.I*(fcp.v - gnd.v)")
    else:
        _ultracapacitor_bank(T, "(-UC.vc*UC.p.i + UC.vc^2/Rleak_uc + FC.I*(fcp.v - gnd.v))",
                             "energy out of the supplies (capacitance, stack)")
        T.line("FC fcp gnd fuel_cell N=N_fc Acell=A_fc")
        T.line("VF fcp gnd vfc voltage_sensor")
        T.line("CS fcp fci ifc current_sensor")
        T.line("DC fci gnd bus gnd dfc dcdc_avg topology=1 L=L_dc RL=RL_dc i0=I_fc0")
        T.line("VR vbus_ref signal_const value=V_bus")
        T.line("EB vbus_ref vbus ebus signal_sum ka=1 kb=-1")
        T.line("PB ebus ifc_ref pi kp=kp_bus ki=ki_bus ymin=I_fc0 ymax=I_fc kaw=ki_bus/kp_bus "
               "xi0=I_fc0")
        T.line("CC vfc vbus ifc ifc_ref dfc boost_current_control kc=L_dc*wc")
        T.meter("e_ldc", "boost converter inductor", "RL_dc*DC.i^2")
        T.output("E_loss_dcdc", "e_ldc")
    T.output("E_batt_out", "e_so")
    T.output("E_batt_in", "e_si")
    T.output("V_bus", "vbus")


def _ultracapacitor_bank(T: _Text, p_out: str, out_doc: str) -> None:
    """The ultracapacitor on the bus, alone or recharged by a fuel cell: ``p_out`` [W] is the
    power the supplies give the bus (its positive part metered as ``e_so``, described by
    ``out_doc``, the negative part as ``e_si``)."""
    T.line("UC bus gnd ultracapacitor C=C_uc Rs=Rs_uc Rleak=Rleak_uc v0=V_uc")
    T.meter("e_so", out_doc, f"max({p_out}, 0)")
    T.meter("e_si", "energy back into the capacitance", f"max(-{p_out}, 0)")
    T.meter("e_lsup", "ultracapacitor resistance and leakage",
            "Rs_uc*UC.p.i^2 + UC.vc^2/Rleak_uc")
    T.output("soc", "(UC.vc/V_uc)^2")
    T.output("P_batt", p_out)
    T.output("E_loss_ultracapacitor", "e_lsup")


def _drive(T: _Text, motor: str, k: int) -> None:
    T.part(f"drive of wheel {k}: motor shaft sh{k}m, wheel shaft sh{k}")
    if motor == "pmsm":
        T.line(f"REF{k} tcmd wm{k} vbus idr{k} iqr{k} pmsm_foc_reference K=K p=p Ld=Ls Lq=Ls "
               "Tmax=Tmax Pmax=Pmax Imax=Imax")
        T.line(f"INV{k} bus gnd a{k} b{k} c{k} th{k} wm{k} idr{k} iqr{k} inverter_foc p=p Ld=Ls Lq=Ls "
               "psim=K/p")
        T.line("+   kp=Ls*wc ki=Rs*wc Ron=Ron ksw=ksw")
        T.line(f"M{k} a{k} b{k} c{k} sh{k}m th{k} pmsm_dq Ld=Ls Lq=Ls Rs=Rs K=K p=p")
        T.meter(f"e_lm{k}", f"motor {k} copper", f"1.5*Rs*(M{k}.id^2 + M{k}.iq^2)")
    elif motor == "dc":
        T.line(f"TL{k} tcmd wm{k} te{k} torque_limit Tmax=Tmax Pmax=Pmax")
        T.line(f"KI{k} te{k} iar{k} gain k=1/Kdc")
        T.line(f"CH{k} bus gnd mp{k} mn{k} iar{k} chopper_ic kp=La*wc ki=Ra*wc")
        T.line(f"M{k} mp{k} mn{k} sh{k}m dc_motor R=Ra L=La K=Kdc")
        T.meter(f"e_lm{k}", f"motor {k} armature copper", f"Ra*M{k}.ia^2")
    else:
        T.line(f"REF{k} tcmd wm{k} idr{k} iqr{k} th{k} ws{k} im_foc_reference p=p Rr=Rr Llr=Llr "
               "Lm=Lm idn=idn wb=wb")
        T.line("+   Tmax=Tmax Pmax=Pmax")
        T.line(f"INV{k} bus gnd a{k} b{k} c{k} th{k} wm{k} idr{k} iqr{k} inverter_foc p=p Ld=sLs "
               "Lq=sLs psim=0")
        T.line("+   kp=sLs*wc ki=Rs*wc Ron=Ron ksw=ksw")
        T.line(f"M{k} a{k} b{k} c{k} sh{k}m th{k} ws{k} induction_dq Rs=Rs Rr=Rr Lls=Lls Llr=Llr "
               "Lm=Lm p=p")
        T.meter(f"e_lm{k}", f"motor {k} copper, stator and rotor",
                f"1.5*(Rs*(M{k}.isd^2 + M{k}.isq^2) + Rr*(M{k}.ird^2 + M{k}.irq^2))")
    if motor != "dc":  # the AC motors' inverters
        T.meter(f"e_li{k}", f"inverter {k}", f"INV{k}.Ploss")
    T.line(f"SM{k} sh{k}m wm{k} speed_sensor")
    T.line(f"GR{k} sh{k}m sh{k} gear N=N eta=eta_gear")
    T.meter(f"e_lg{k}", f"gear {k}",
            f"if(GR{k}.a.tau*sh{k}m.w >= 0, (1 - eta_gear)*GR{k}.a.tau*sh{k}m.w, "
            f"(1 - 1/eta_gear)*GR{k}.a.tau*sh{k}m.w)")


def _wheels_and_body(T: _Text, body: str, driven: tuple[int, ...], motor: str) -> None:
    T.part("wheels with their friction brakes (brk: the brakes' command), and the body")
    planar = body == "planar"
    for k in WHEELS:
        hub = f"h{k}" if planar else "hub"
        alpha = (" af" if k in FRONT else " ar") if planar else ""
        J = "Jd" if k in driven else "Jw"
        T.line(f"BR{k} sh{k} brk brake Tmax=Tbrake/4")
        T.line(f"W{k} sh{k} {hub}{alpha} wheel Rw=Rw J={J} Fz=Fz")
    if planar:
        T.line("ST steer signal_const value=delta")
        T.line("VEH h1 h2 h3 h4 steer af ar vehicle_planar Mv=M Jv=Jv lf=lf lr=lr Cf=Cf Cr=Cr "
               "hcg=hcg d=d")
        T.line("+   Af=Af Cpx=Cd Crr=Crr g=g")
        T.line("SV h2 vveh velocity_sensor")
        v, x = "VEH.vx", "VEH.X"
        kin = "0.5*M*(VEH.vx^2 + VEH.vy^2) + 0.5*Jv*VEH.r^2"
        wheel_p = " + ".join(f"W{k}.Ft*h{k}.v" for k in WHEELS)
    else:
        T.line("VEH hub vehicle_longitudinal M=M Cd=Cd A=Af Crr=Crr g=g")
        T.line("SV hub vveh velocity_sensor")
        v, x = "hub.v", "VEH.x"
        kin = "0.5*M*hub.v^2"
        wheel_p = "(" + " + ".join(f"W{k}.Ft" for k in WHEELS) + ")*hub.v"
    kin += " + " + " + ".join(f"0.5*{'Jd' if k in driven else 'Jw'}*sh{k}.w^2" for k in WHEELS)
    T.meter("e_wo", "tractive energy at the tyres", f"max({wheel_p}, 0)")
    T.meter("e_wi", "braking energy at the tyres", f"max(-({wheel_p}), 0)")
    T.meter("e_road", "aerodynamic drag and rolling resistance", f"(VEH.Fa + VEH.Fr)*{v}")
    T.meter("e_lbrake", "friction brakes", " + ".join(f"BR{k}.T*sh{k}.w" for k in WHEELS))
    T.meter("e_ltyre", "tyre slip", " + ".join(f"W{k}.Ft*(Rw*W{k}.w - W{k}.ut)" for k in WHEELS))
    T.output("v", v)
    T.output("x", x)
    T.output("P_wheel", wheel_p)
    T.output("E_wheel_out", "e_wo")
    T.output("E_wheel_in", "e_wi")
    T.output("E_road", "e_road")
    T.output("E_kin", kin)
    T.output("E_loss_motors", " + ".join(f"e_lm{k}" for k in driven))
    if motor != "dc":
        T.output("E_loss_inverters", " + ".join(f"e_li{k}" for k in driven))
    T.output("E_loss_gears", " + ".join(f"e_lg{k}" for k in driven))
    T.output("E_loss_brakes", "e_lbrake")
    T.output("E_loss_tyres", "e_ltyre")
    T.output(f"w{driven[0]}", f"sh{driven[0]}m.w")


def _driver(T: _Text, body: str, nm: int) -> None:
    T.part("driver and brake blending: force request F, torque command tcmd (each motor), brk")
    T.line("DRV vveh F vref driver cycle=cycle kff=M+(4*Jw+n_motors*N^2*Jm)/Rw^2 kp=kp_drv "
           "ki=ki_drv")
    T.line("BL F vveh tcmd brk brake_blend Rw=Rw N=N eta=eta_gear nm=n_motors Tregen=Tmax "
           "Tbrake=Tbrake")
    T.line("+   v_on=v_on v_off=v_off regen=regen")
    T.output("v_ref", "vref")
    T.output("F_req", "F")
    T.output("T_cmd", "tcmd")
    T.output("brake", "brk")


def _assemble(T: _Text) -> str:
    out = list(T.head)
    out.append("")
    out.append("* ======== parameters ============================================================")
    out += T.params
    out.append("")
    out.append("* ======== the vehicle ===========================================================")
    out += T.body
    out.append("")
    out.append("* ======== energy meters [J]: integrals of the powers, at the solver's step ========")
    out += T.meters
    out += T.rates
    out.append("")
    out.append("* ======== outputs (eleves_cir/results/summary.py convention) and the analysis =============")
    out += sorted(T.outputs, key=lambda s: s.split()[1].lower())
    out.append(".tran step=1m stop=25 interval=0.1")
    return "\n".join(out) + "\n"


def all_combinations() -> list[tuple[str, str, str, str]]:
    """Every (config, motor, supply, body) the builder knows (72)."""
    return [(c, m, s, b) for c in CONFIGS for m in MOTORS for s in SUPPLIES for b in BODIES]
