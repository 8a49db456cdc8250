* cap_across_sine.sp: ngspice twin of cap_across_sine.cir (element lines; tests/validation/
* ngspice.py adds the options, .tran and the control block).  The capacitor's current through a
* 0 V sense source.
V1 in 0 SIN(0 10 1k)
VS in a 0
C1 a 0 10u IC=0
R1 in 0 100
