* op_diode.sp: ngspice twin of op_diode.cir (the diode model: IS = 1e-14, N = 1, no RS)
V1 in 0 DC 5
R1 in a 1k
D1 a 0 DX
R2 in m 2.2k
R3 m 0 1k
.model DX D(IS=1e-14 N=1)
