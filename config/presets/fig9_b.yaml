# Fig. 9 case B: ROSTA suspension.
# Table 1 row "5a, 7b, 7d" (as table1_5a_7b_7d) on the Fig. 9 drive.
inherits: _fig9_drive
conveyor:
  k_x: 1.68e5
  k_y: 6.2e4
  k_psi: 2.93e4
