# Table 1 row "4": Fig. 4 steady state
inherits: _common
conveyor:
  k_x: 1.65e5
  k_y: 1.35e4
  k_psi: 2.25e4
