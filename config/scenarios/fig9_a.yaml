# Fig. 9 case A, soft suspension (paper: synchronism lost while dM = 0.6 N m, 80-90 s; eq 4.3: 0.54 N m).
# Start-up from rest to 50 Hz; the differential load of eq 4.5 is switched on at t = 30 s
# with 0.1 N m and raised by 0.1 N m every 10 s (1.2 N m from t = 140 s to the end).
description: "Fig. 9 case A, soft suspension (paper: synchronism lost while dM = 0.6 N m, 80-90 s; eq 4.3: 0.54 N m)"
preset: fig9_a
duration: 150.0         # [s]
dt: 0.001               # [s]
decimation: 10
initial:
  phi1: 0.0
  phi2: 3.14159
setpoint:
  - {type: step, t: 0.0, frequency_hz: 50.0}
loads:
  delta_m_load:
    - {type: staircase, t: 30.0, value: 0.1, increment: 0.1, period: 10.0}   # [N m] eq 4.5
