* buck_d37.sp: ngspice twin of buck_d37.cir (element lines; tests/validation/ngspice.py adds the
* options, .tran and the control block).  The gate is a 0/1 pulse whose 1 ns edges cross the
* switch's threshold 0.5 ns after the instants of the .cir's pwm (the whole waveform shifted by
* 0.5 ns, the on-time exactly D/fs).  The diode is a switch controlled by its own voltage,
* anode minus cathode, with no hysteresis: on above 0 V, off below (the .cir's diode: on when
* forward biased, off when its current, Ron times its voltage, reverses).
.param D=0.37 fs=23.7k TR=1n
V1 in 0 48
VP gate 0 PULSE(0 1 0 {TR} {TR} {D/fs-TR} {1/fs})
S1 in sw gate 0 SWG
.model SWG SW(VT=0.5 VH=0 RON=1m ROFF=1meg)
S2 0 sw 0 sw SWD
.model SWD SW(VT=0 VH=0 RON=1m ROFF=1meg)
L1 sw out 100u IC=0
C1 out 0 100u IC=0
R1 out 0 2
