# Table 1 row "5b, 7c": Fig. 5b, 7, 8; Fig. 9 case C (ROSTA AB D, 5x k_x). The default preset.
inherits: _common
conveyor:
  k_x: 8.4e5
  k_y: 6.2e4
  k_psi: 1.37e5
