# Fig. 5b as a study (eq 3.4): which state the vibrators of Table 1 row "5b, 7c" settle in, at
# 41 rotor speeds from 80 to 180 rad/s, started near the undesired (alpha = 0.7 rad) and near
# the desired state (alpha = 2.5 rad). The sign of G changes at 99.1, 128.1 and 137.7 rad/s
# (docs/reproduction.md); predicted_state is the twin's analysis at the final speed.
# The Blekhman criterion (eq 3.1) assumes constant speeds (eq 2.13): a 20 N m drive with 10 %
# rated slip holds them within 1 % while alpha moves (test/test_reproduction.py, Fig. 5).
# Run: vibsync-sweep fig5b_speeds --csv fig5b_speeds.csv   (82 runs of 30 s)
description: "Fig. 5b: settled state of row 5b/7c at 41 speeds from two initial phases"
scenario:
  preset: table1_5b_7c
  overrides:
    motor: {rated_torque: 20.0, rated_slip: 0.1, breakdown_torque_ratio: 2.5}
  duration: 30.0          # [s]
  decimation: 20
  initial: {phi1: 0.0, phi2: 0.7, omega1: 157.08, omega2: 157.08, omega_s: 157.08}
  setpoint:
    - {type: step, t: 0.0, omega_s: 157.08}   # [rad/s] held: the axis below sets it
axes:
  - name: alpha0          # [rad] initial phase difference phi2 - phi1
    key: initial.phi2
    values: [0.7, 2.5]
  - name: speed           # [rad/s] rotors started at it, inverter held at it
    key: [initial.omega1, initial.omega2, initial.omega_s, "setpoint[0].omega_s"]
    linspace: [80.0, 180.0, 41]
