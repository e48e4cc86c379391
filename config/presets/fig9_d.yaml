# Fig. 9 case D: case B with the synchronization plane below the centre of gravity.
# The paper gives no offset: 0.1 m below C is chosen.
inherits: fig9_b
conveyor:
  eta10: -0.1
