# Table 1 row "7a, 7e": Fig. 9 case A (soft suspension)
inherits: _common
conveyor:
  k_x: 4.2e4
  k_y: 1.85e4
  k_psi: 7.34e3
