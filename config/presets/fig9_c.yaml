# Fig. 9 case C: ROSTA AB D suspension, k_x 5x that of case B
inherits: table1_5b_7c
