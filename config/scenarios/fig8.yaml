# Fig. 8: the Fig. 7 run with rubber-like suspension damping xi = 0.06 on every coordinate.
# Paper: fewer passes between the desired and undesired states than in Fig. 7. Ramp and the
# 0.02 N m motor asymmetry as in fig7.yaml.
description: "Fig. 8: as Fig. 7 with relative damping 0.06 on all coordinates (paper: fewer switches)"
preset: table1_5b_7c
overrides:
  conveyor:
    damping_ratio_x: 0.06
    damping_ratio_y: 0.06
    damping_ratio_z: 0.06
    damping_ratio_psi: 0.06
    damping_ratio_theta: 0.06
    damping_ratio_phi: 0.06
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
