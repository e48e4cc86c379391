# The calibration run (docs/calibration.md, vibsync-fit): in operation at 50 Hz (a start-up from rest
# at 50 Hz is captured at a resonance of row 5b), 15 s there, then the inverter runs down to 5 Hz at
# 1.5 rad/s^2 through the suspension's resonances, and holds 5 s.
# A recording of this run (the IMU at 200 Hz or more) is what vibsync-fit reads.
description: "Calibration run-down: 50 Hz, then down to 5 Hz at 1.5 rad/s^2 (docs/calibration.md)"
preset: table1_5b_7c
duration: 120.0         # [s]
dt: 0.001               # [s]
decimation: 2           # 500 Hz output
initial:
  phi1: 0.0
  phi2: 3.14159
  omega1: 157.08        # [rad/s] the rotors at 50 Hz
  omega2: 157.08
  frequency_hz: 50.0
  body: orbit
setpoint:
  - {type: step, t: 0.0, frequency_hz: 50.0}
  - {type: ramp, t0: 15.0, t1: 109.25, omega_s: 15.708}  # [rad/s] 141.4 rad/s in 94.25 s: 1.5 rad/s^2
loads:
  delta_m_load:
    - {type: step, t: 0.0, value: 0.02}       # [N m] motor asymmetry (eq 4.5), as in fig7
