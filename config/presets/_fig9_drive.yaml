# The Fig. 9 drive: softer motors and heavier vibrators than the stiff drive of _common.yaml
# (Figs. 4-8). Not a preset of its own (the underscore); fig9_a ... fig9_e inherit it.
# Why two drives, and why these values: docs/drive.md ("Two drives").
inherits: _common
conveyor:
  J_w: 0.05             # [kg m^2] vibrator about its own axis: holds row 5b's desired state at 50 Hz
  J_xy: 0.025           # [kg m^2] half of J_w, as in _common.yaml
motor:
  rated_slip: 0.05      # [1] slip stiffness ~0.13 N m s/rad: a phase past M_sync,max slips within one
                        # 10 s step of the Fig. 9 staircase (case A at 0.6 N m)
