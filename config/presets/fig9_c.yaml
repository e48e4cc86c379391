# Fig. 9 case C: ROSTA AB D suspension, k_x 5x that of case B.
# Table 1 row "5b, 7c" (as table1_5b_7c) on the Fig. 9 drive.
inherits: _fig9_drive
conveyor:
  k_x: 8.4e5
  k_y: 6.2e4
  k_psi: 1.37e5
