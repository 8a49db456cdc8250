* ac_rlc.sp: ngspice twin of ac_rlc.cir
V1 in 0 DC 1 AC 1
R1 in a 10
L1 a b 1m
C1 b 0 10u
RL b 0 50
L2 b c 2.5m
C2 c 0 1u
