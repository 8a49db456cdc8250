* dclink_ideal.sp: ngspice twin of dclink_ideal.cir (element lines; tests/validation/ngspice.py
* adds the options, .tran and the control block).  The chopped current as in dclink_esr.sp.
.param I=20 D=0.5 fs=20k TR=1n
I1 0 bus PULSE({I} 0 {D/fs-TR/2} {TR} {TR} {(1-D)/fs-TR} {1/fs})
R1 bus n1 50m
VS1 n1 m1 0
C1 m1 0 470u IC=0
VS2 bus m2 0
C2 m2 0 10u IC=0
VS3 bus m3 0
C3 m3 0 1u IC=0
RB bus 0 2
