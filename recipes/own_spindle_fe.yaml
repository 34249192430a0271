# Your own spindle, from a finite-element rotor model and a vendor-style filtered controller
# (see README, "Your own spindle"). The rotor's first bending mode (887 Hz) has its node almost
# on the bearings with the sensors at the ends: a plain PID destabilises it, PID + notch does not.
name: own-spindle-fe
dt_s: 1.0e-4
plant:
  source: fe
  fe:
    path: examples/hard_rotor_fe.npz  # M, K, G (free-free), z; per node [x, y, theta_x, theta_y]
    dof_layout: xy_theta              # or ross6: [x, y, z, alpha, beta, gamma] per node
    n_modes_per_plane: 16
    modal_damping: 0.005
    unbalance_position_m: 0.30
    unbalance_mass_kg: 3.5
  front_bearing: {position_m: 0.12, capacity_n: 1600.0}
  rear_bearing: {position_m: 0.48, capacity_n: 1200.0}
  sensors: {positions_m: [0.0, 0.6]}
  touchdown: {positions_m: [0.12, 0.48]}
  speeds_hz: [0.0, 250.0, 500.0]
experiment:
  controller:
    kind: chain
    sensor_to_actuator_deg: 45.0
    front:
      - {type: pid, kp_v_per_um: 0.015, ki_v_per_um_s: 0.3, kd_v_s_per_um: 2.0e-5, derivative_lowpass_hz: 800.0}
      - {type: notch, f_hz: 850.0, zeta_zero: 0.02, zeta_pole: 0.3}
    rear:
      - {type: pid, kp_v_per_um: 0.015, ki_v_per_um_s: 0.3, kd_v_s_per_um: 2.0e-5, derivative_lowpass_hz: 800.0}
      - {type: notch, f_hz: 850.0, zeta_zero: 0.02, zeta_pole: 0.3}
  prbs: {amplitude_v: 0.3, clock_divider: 3, duration_s: 6.0, validation_duration_s: 3.0}
verify:
  scenarios:
    - {kind: levitate, name: levitate}
    - {kind: liftoff_lqgi, name: liftoff_lqgi}
    - {kind: step_force, name: step_force}
