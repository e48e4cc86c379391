# Held speeds (issue 18): Fig. 9 case D on the Fig. 9 drive. The inverter holds each speed for 60 s; the rotors start at it,
# alpha0 = 0.05 rad (near the undesired state) or pi - 0.05 (near the desired), the body at rest or on the
# analysis orbit of that phase. Each row compares the outcome (state and speed over the last 10 s) with what
# held.held_outcome predicts for that setpoint and start (compare: held; columns outcome, omega_settled,
# outcome_predicted, omega_predicted, agrees; held_speeds.py, docs/model.md "Held speeds").
# Run: nice -n 10 vibsync-sweep held_speeds_fig9_d --csv held_speeds_fig9_d.csv   (160 runs of 60 s)
description: "held speeds: Fig. 9 case D on the Fig. 9 drive, 40 speeds x 2 phases x 2 body starts, 60 s each"
compare: held
scenario:
  preset: fig9_d
  duration: 60.0          # [s]
  decimation: 50
  initial: {phi1: 0.0, phi2: 0.05, omega1: 100.0, omega2: 100.0, omega_s: 100.0, body: rest}
  setpoint:
    - {type: step, t: 0.0, omega_s: 100.0}   # [rad/s] held: the axis below sets it
axes:
  - name: body
    key: initial.body
    values: [rest, orbit]
  - name: alpha0          # [rad] initial phase difference phi2 - phi1
    key: initial.phi2
    values: [0.05, 3.0916]
  - name: speed           # [rad/s] rotors started at it, inverter held at it
    key: [initial.omega1, initial.omega2, initial.omega_s, "setpoint[0].omega_s"]
    linspace: [45.0, 95.0, 40]
