# Fig. 9 case B: ROSTA suspension
inherits: table1_5a_7b_7d
