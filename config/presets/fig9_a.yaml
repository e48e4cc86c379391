# Fig. 9 case A: soft suspension, suspension frequencies >= 4x below 157 rad/s
inherits: table1_7a_7e
