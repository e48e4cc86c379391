# Fig. 7: Table 1 row "5b, 7c" (k_x 5x higher, ROSTA AB D), low damping xi = 0.01 (the
# preset's default). Start-up to 50 Hz, then the inverter slows down to 80 rad/s at
# 77.08 rad/s / 150 s = 0.51 rad/s^2, slowly enough for the rotors to follow quasi-statically
# (at 1.3 rad/s^2 the phase has no time to turn over in the narrow 128-138 rad/s window).
# A differential load of 0.02 N m (2 % of M_n) stands for the motors never being exactly
# equal: without any asymmetry the symmetric model stays on the unstable equilibrium alpha = pi.
# Paper: desired at 157.1 rad/s; undesired below ~140 rad/s, desired again below ~130 rad/s,
# undesired again below ~100 rad/s.
description: "Fig. 7: row 5b/7c, damping 0.01, 50 Hz then ramp down to 80 rad/s (paper: switches at ~140, ~130, ~100 rad/s)"
preset: table1_5b_7c
duration: 175.0         # [s]
dt: 0.001               # [s]
decimation: 10
initial:
  phi1: 0.0
  phi2: 3.14159
setpoint:
  - {type: step, t: 0.0, frequency_hz: 50.0}
  - {type: ramp, t0: 15.0, t1: 165.0, omega_s: 80.0}  # [rad/s] 0.51 rad/s^2
loads:
  delta_m_load:
    - {type: step, t: 0.0, value: 0.02}       # [N m] motor asymmetry (eq 4.5)
