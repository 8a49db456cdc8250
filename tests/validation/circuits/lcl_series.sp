* lcl_series.sp: ngspice twin of lcl_series.cir (element lines; tests/validation/ngspice.py adds
* the options, .tran and the control block).  SIN(VO VA f): VO + VA·sin(2·pi·f·t).
V1 in 0 SIN(0 100 500)
L1 in a 1m IC=0
L1B a b 0.5m IC=0
RD b d 2
C1 d 0 10u IC=0
L2 b out 0.5m IC=0
RL out 0 10
