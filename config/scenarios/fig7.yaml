# Fig. 7: Table 1 row "5b, 7c" (k_x 5x higher, ROSTA AB D), low damping xi = 0.01 (the
# preset's default). Start-up to 50 Hz, then the inverter slows down to 80 rad/s at
# 77.08 rad/s / 60 s = 1.28 rad/s^2, slowly enough for the rotors to follow quasi-statically.
# Paper: desired at 157.1 rad/s; undesired below ~140 rad/s, desired again below ~130 rad/s,
# undesired again below ~100 rad/s.
description: "Fig. 7: row 5b/7c, damping 0.01, 50 Hz then ramp down to 80 rad/s (paper: switches at ~140, ~130, ~100 rad/s)"
preset: table1_5b_7c
duration: 85.0          # [s]
dt: 0.001               # [s]
decimation: 10
initial:
  phi1: 0.0
  phi2: 3.14159
setpoint:
  - {type: step, t: 0.0, frequency_hz: 50.0}
  - {type: ramp, t0: 15.0, t1: 75.0, omega_s: 80.0}   # [rad/s] 1.28 rad/s^2
