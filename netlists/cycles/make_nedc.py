"""Generate nedc.csv, the New European Driving Cycle, from its regulatory definition.

The NEDC (UNECE Regulation No. 101, and No. 83 Annex 4 to which it refers) is four elementary
urban cycles (ECE-15, Part One, 195 s each) followed by one extra-urban cycle (EUDC, Part Two,
400 s): 1180 s.  Each part is defined as a table of operations (idling, acceleration, gear change,
steady speed, deceleration) with their speeds and durations; the speed is piecewise linear
between the breakpoints below.  During a gear change the speed is held.

Output: ``time_s,speed_mps`` at 1 Hz from 0 to 1180 s, the format of the other cycles here.

    python netlists/cycles/make_nedc.py            # writes nedc.csv beside this script
    python netlists/cycles/make_nedc.py --check    # exit 1 if nedc.csv differs from the definition

Only the standard library is used.
"""

from __future__ import annotations

import sys
from pathlib import Path

# Part One, elementary urban cycle (ECE-15): (duration [s], speed at the end [km/h]) per
# operation of R83 Annex 4, table 1, starting from rest.  The numbers in comments are the
# operation numbers and the nominal acceleration [m/s^2] of the regulation.
ECE15 = (
    (11, 0),    # 1 idling
    (4, 15),    # 2 acceleration 1.04
    (8, 15),    # 3 steady speed
    (2, 10),    # 4 deceleration -0.69
    (3, 0),     # 5 deceleration, clutch disengaged -0.92
    (21, 0),    # 6 idling
    (5, 15),    # 7 acceleration 0.83
    (2, 15),    # 8 gear change
    (5, 32),    # 9 acceleration 0.94
    (24, 32),   # 10 steady speed
    (8, 10),    # 11 deceleration -0.75
    (3, 0),     # 12 deceleration, clutch disengaged -0.92
    (21, 0),    # 13 idling
    (5, 15),    # 14 acceleration 0.83
    (2, 15),    # 15 gear change
    (9, 35),    # 16 acceleration 0.62
    (2, 35),    # 17 gear change
    (8, 50),    # 18 acceleration 0.52
    (12, 50),   # 19 steady speed
    (8, 35),    # 20 deceleration -0.52
    (13, 35),   # 21 steady speed
    (2, 32),    # 22 gear change (35 -> 32 km/h)
    (7, 10),    # 23 deceleration -0.86
    (3, 0),     # 24 deceleration, clutch disengaged -0.92
    (7, 0),     # 25 idling
)

# Part Two, extra-urban cycle (EUDC), R83 Annex 4, table 2.
EUDC = (
    (20, 0),    # 1 idling
    (5, 15),    # 2 acceleration 0.83
    (2, 15),    # 3 gear change
    (9, 35),    # 4 acceleration 0.62
    (2, 35),    # 5 gear change
    (8, 50),    # 6 acceleration 0.52
    (2, 50),    # 7 gear change
    (13, 70),   # 8 acceleration 0.43
    (50, 70),   # 9 steady speed
    (8, 50),    # 10 deceleration -0.69
    (69, 50),   # 11 steady speed
    (13, 70),   # 12 acceleration 0.43
    (50, 70),   # 13 steady speed
    (35, 100),  # 14 acceleration 0.24
    (30, 100),  # 15 steady speed
    (20, 120),  # 16 acceleration 0.28
    (10, 120),  # 17 steady speed
    (16, 80),   # 18 deceleration -0.69
    (8, 50),    # 19 deceleration -1.04
    (10, 0),    # 20 deceleration, clutch disengaged -1.39
    (20, 0),    # 21 idling
)


def breakpoints() -> list[tuple[int, float]]:
    """(time [s], speed [km/h]) at every breakpoint of 4 x ECE-15 + EUDC, from (0, 0)."""
    pts = [(0, 0.0)]
    for part in (ECE15,) * 4 + (EUDC,):
        for duration, speed in part:
            pts.append((pts[-1][0] + duration, float(speed)))
    return pts


def speed_at(t: float, pts: list[tuple[int, float]]) -> float:
    """Speed [km/h] at time t, linear between breakpoints."""
    for (t0, v0), (t1, v1) in zip(pts, pts[1:]):
        if t0 <= t <= t1:
            return v0 + (v1 - v0) * (t - t0) / (t1 - t0)
    return pts[-1][1]


def csv_text() -> str:
    pts = breakpoints()
    lines = ["time_s,speed_mps"]
    for t in range(0, pts[-1][0] + 1):
        v = speed_at(t, pts) / 3.6
        lines.append(f"{t},{round(v, 6):.6f}".rstrip("0").rstrip("."))
    return "\n".join(lines) + "\n"


def main(argv: list[str]) -> int:
    out = Path(__file__).resolve().parent / "nedc.csv"
    text = csv_text()
    if "--check" in argv:
        if out.read_text(encoding="utf-8") != text:
            print(f"{out}: differs from the definition (run make_nedc.py)", file=sys.stderr)
            return 1
        print(f"{out}: up to date")
        return 0
    out.write_text(text, encoding="utf-8")
    print(f"wrote {out}: {text.count(chr(10)) - 1} samples")
    return 0


if __name__ == "__main__":
    raise SystemExit(main(sys.argv[1:]))
