* rectifier_rc.sp: ngspice twin of rectifier_rc.cir.  The diode is a 0.7 V source in series with
* a switch controlled by the pair's voltage, anode minus cathode, at a threshold of 0.7 V with
* no hysteresis: on, v = 0.7 + Ron·i (the .cir's diode); off, the switch's 1 Mohm after the
* 0.7 V (the .cir's blocking diode has Roff alone: they differ by 0.7 uA).
V1 src 0 SIN(0 10 50)
RS src in 1
VF in k 0.7
S1 k out in out SWD
.model SWD SW(VT=0.7 VH=0 RON=10m ROFF=1meg)
C1 out 0 100u IC=0
R1 out 0 100
