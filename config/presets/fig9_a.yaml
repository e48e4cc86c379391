# Fig. 9 case A: soft suspension, suspension frequencies >= 4x below 157 rad/s.
# Table 1 row "7a, 7e" (as table1_7a_7e) on the Fig. 9 drive.
inherits: _fig9_drive
conveyor:
  k_x: 4.2e4
  k_y: 1.85e4
  k_psi: 7.34e3
