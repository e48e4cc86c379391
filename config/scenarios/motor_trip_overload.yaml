# Issue 14: as motor_trip, but when motor 2 trips its vibrator's bearing loss rises too (a seizing
# bearing: 0.012 N m s/rad more, 1.9 N m at 157 rad/s), beyond what the trough can carry: the
# maintenance margin is -0.31 N m (analysis.maintenance_margin). Vibrator 2 falls out of step
# within half a second and runs down (rocked by the trough near standstill). At t = 40 s the
# bearing is free and the supply back, but the vibrator does not come back in step: it runs up only
# to the trough's y resonance (27 rad/s) and hangs there (Sommerfeld effect) while vibrator 1 runs
# on at 50 Hz; the pair stays unsynchronized to the end (a plant stops and restarts the line).
description: "Motor 2 trips at 50 Hz with a seizing bearing: out of step, runs down, hangs at 27 rad/s after the supply returns"
preset: table1_5b_7c
duration: 60.0          # [s]
dt: 0.001               # [s]
decimation: 10
initial:
  phi1: 0.0
  phi2: 3.14159
setpoint:
  - {type: step, t: 0.0, frequency_hz: 50.0}
faults:
  - {t: 20.0, motor_supply: [true, false], bearing_loss: [0.0, 0.012]}   # [N m s/rad]
  - {t: 40.0, motor_supply: [true, true], bearing_loss: [0.0, 0.0]}
