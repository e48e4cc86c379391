# Issue 14: motor 2 loses its supply at the working speed and gets it back (docs/faults.md).
# Default preset (Table 1 row "5b, 7c"), start-up from rest to 50 Hz in the desired phase; at
# t = 20 s motor 2 trips (no torque, m_el2 = 0), at t = 40 s its supply returns. Vibrator 2 keeps
# turning in step, driven through the trough alone (vibrational maintenance of rotation): the
# analysis' maintenance margin at 157 rad/s is +1.57 N m (analysis.maintenance_margin; it needs
# only its bearing loss, 0.08 N m), and the pair stays desired throughout.
description: "Motor 2 trips at 50 Hz (20-40 s): its vibrator stays in step, driven through the trough"
preset: table1_5b_7c
duration: 60.0          # [s]
dt: 0.001               # [s]
decimation: 10          # output at 100 Hz
initial:                # rotors at rest, the desired phase alpha = pi to start from
  phi1: 0.0
  phi2: 3.14159
setpoint:
  - {type: step, t: 0.0, frequency_hz: 50.0}
faults:
  - {t: 20.0, motor_supply: [true, false]}     # motor 2 loses its supply
  - {t: 40.0, motor_supply: [true, true]}      # and gets it back
