# Fig. 4: steady state of the full model against the analytical solution eq 2.15.
# Table 1 row "4"; start-up from rest to 50 Hz (omega_s = 157.08 rad/s), then the
# differential load dM = 0.5 N m of eq 4.5 from t = 10 s. The paper reports alpha = -2.44 rad.
description: "Fig. 4 steady state: Table 1 row 4, 50 Hz, dM = 0.5 N m from t = 10 s (paper: alpha = -2.44 rad)"
preset: table1_4
duration: 30.0          # [s]
dt: 0.001               # [s]
decimation: 10          # output at 100 Hz
initial:                # rotors at rest, the desired phase alpha = pi to start from
  phi1: 0.0
  phi2: 3.14159
setpoint:
  - {type: step, t: 0.0, frequency_hz: 50.0}
loads:
  delta_m_load:
    - {type: step, t: 10.0, value: 0.5}        # [N m] eq 4.5
