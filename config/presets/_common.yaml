# Values shared by every preset. Table 1 of the paper gives m_k, m_w, J_eta, e, L, beta and
# the stiffness k_x, k_y, k_psi of each row (the row presets set those); everything else the
# paper leaves out is chosen here, once, and documented in docs/model.md ("What the project chose").
# Units: SI (kg, m, rad, N/m, N m/rad, N m, Hz, rad/s, rad/s^2).
conveyor:
  m_k: 77.34            # [kg] Table 1
  m_w: 4.0              # [kg] Table 1
  J_eta: 7.04           # [kg m^2] Table 1, about z (yaw, coordinate Psi)
  J_xi: 1.5             # [kg m^2] chosen: roll about y of a trough long along y
  J_zeta: 7.0           # [kg m^2] chosen: pitch about x, close to J_eta
  J_w: 0.02            # [kg m^2] chosen: vibrator (two eccentric discs + motor rotor) about its own axis
                        # through its centre of mass; see docs/drive.md
  J_xy: 0.01            # [kg m^2] chosen: vibrator about a transverse axis (half of J_w, disc-like)
  e: 0.021              # [m] Table 1
  L: 0.16               # [m] Table 1
  beta: 0.682           # [rad] Table 1
  eta10: 0.0            # [m] synchronization plane through C (paper's typical conveyor)
  k_x: 1.68e5           # [N/m]     overridden by each Table 1 row
  k_y: 6.2e4            # [N/m]
  k_z: 1.0e5            # [N/m]     chosen: vertical suspension, natural frequency 34 rad/s
  k_psi: 2.93e4         # [N m/rad]
  k_theta: 1.5e3        # [N m/rad] chosen: roll, natural frequency ~31 rad/s
  k_phi: 6.0e3          # [N m/rad] chosen: pitch, natural frequency ~29 rad/s
  damping_ratio_x: 0.01     # metal-elastomer joints (Fig. 7: xi ~ 0.01)
  damping_ratio_y: 0.01
  damping_ratio_z: 0.01
  damping_ratio_psi: 0.01
  damping_ratio_theta: 0.01
  damping_ratio_phi: 0.01
motor:                  # a small 4-pole vibromotor, M_n ~ 1 N m (docs/model.md); data chosen in docs/drive.md
  pole_pairs: 2
  rated_torque: 1.0     # [N m]
  rated_slip: 0.005     # [1] at 50 Hz: slip stiffness M_n/(s_n omega_s) ~ 1.3 N m s/rad, stiff enough
                        # for the desired state of row 5b to survive above its Psi resonance
  breakdown_torque_ratio: 2.5
  friction: 0.0005      # [N m s/rad] bearing loss
inverter:
  base_frequency: 50.0  # [Hz] omega_s = 157.08 rad/s with p = 2
  max_frequency: 60.0   # [Hz]
  ramp_up: 31.4         # [rad/s^2] 0 -> 50 Hz in 5 s
  ramp_down: 31.4       # [rad/s^2]
  omega_setpoint: 157.08  # [rad/s] start-up target: 50 Hz
loads:
  delta_m_load: 0.0     # [N m] eq 4.5
  m_load_common: 0.0    # [N m]
# faults: optional (healthy when absent), per rotor [1, 2]; docs/faults.md, e.g.
#   faults: {motor_supply: [true, false], bearing_loss: [0.0, 0.002]}
