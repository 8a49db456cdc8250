* boost_sync.sp: ngspice twin of boost_sync.cir, the elements of dcdc_switched written out for
* topology 1 with sync = 1 (element lines; tests/validation/ngspice.py adds the rest).
* S1 is closed throughout, D1 and SD1 block throughout; S2 is driven by the 0/1 pulse (1 ns
* edges crossing 0.5 at 0.5 ns after the .cir's instants), SD2 by its complement.  D1 is a
* switch controlled by its own voltage (on above 0 V); D2 conducts exactly while SD2 is closed
* here (the current never reverses: 2.6 A at its lowest), so it is a switch on SD2's gate: a
* switch on its own voltage there, beside SD2 switching at S2's instant, stops ngspice
* ("timestep too small").  All switches 1 mohm / 1 Mohm.
.param D=0.45 fs=31.3k TR=1n
V1 in 0 24
VON on 0 1
VP g2 0 PULSE(0 1 0 {TR} {TR} {D/fs-TR} {1/fs})
VQ g4 0 PULSE(1 0 0 {TR} {TR} {D/fs-TR} {1/fs})
.model SWG SW(VT=0.5 VH=0 RON=1m ROFF=1meg)
.model SWD SW(VT=0 VH=0 RON=1m ROFF=1meg)
S1 in a on 0 SWG
* D1 (a switch on its own voltage) and the open SD1
SDA 0 a 0 a SWD
RSA 0 a 1meg
R1 a m 10m
L1 m b 100u IC=0
S2 b 0 g2 0 SWG
* D2 and SD2
SDB b out g4 0 SWG
SSB b out g4 0 SWG
C1 out 0 100u IC=0
R2 out 0 10
