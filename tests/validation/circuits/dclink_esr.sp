* dclink_esr.sp: ngspice twin of dclink_esr.cir (element lines; tests/validation/ngspice.py adds
* the options, .tran and the control block).  The chopped current is written independently of
* the .cir's switches: a 20 A / 0 A pulse current into the bus, high from k/fs for D/fs, whose
* 1 ns edges are centred on the switching instants (so it carries the same charge).  The
* capacitor currents are read through 0 V sense sources.
.param I=20 D=0.5 fs=20k TR=1n
I1 0 bus PULSE({I} 0 {D/fs-TR/2} {TR} {TR} {(1-D)/fs-TR} {1/fs})
R1 bus n1 50m
VS1 n1 m1 0
C1 m1 0 470u IC=0
R2 bus n2 5m
VS2 n2 m2 0
C2 m2 0 10u IC=0
R3 bus n3 0.5
VS3 n3 m3 0
C3 m3 0 1u IC=0
RB bus 0 2
