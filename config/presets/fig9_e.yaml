# Fig. 9 case E: case A with the synchronization plane below the centre of gravity.
# The paper gives no offset: 0.1 m below C is chosen.
inherits: fig9_a
conveyor:
  eta10: -0.1
