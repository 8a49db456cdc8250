* hysteresis_rl.sp: ngspice twin of netlists/examples/hysteresis_rl.cir (a 10 A, 50 Hz reference,
* band +-0.5 A, +-100 V on R = 1 ohm, L = 10 mH).  The relay is a switch with hysteresis on the
* error err = iref - i (on above +0.5, off below -0.5, off at first: the .cir's relay starts
* low) that ties node q to 1 V (Roff 1e12, q read through 1 kohm); the bridge voltage is the
* ideal B source 100·(2·v(q) - 1).  The current is read through the 0 V source VS.
Berr err 0 V = 10*sin(2*pi*50*time) - i(VS)
VONE one 0 1
SQ one q err 0 SWH OFF
.model SWH SW(VT=0 VH=0.5 RON=1m ROFF=1e12)
RQ q 0 1k
Bmid mid 0 V = 100*(2*v(q)*(1k + 1m)/1k - 1)
VS mid load 0
R1 load a 1
L1 a 0 10m IC=0
