# Table 1 row "5a, 7b, 7d": Fig. 5a; Fig. 9 case B (ROSTA)
inherits: _common
conveyor:
  k_x: 1.68e5
  k_y: 6.2e4
  k_psi: 2.93e4
