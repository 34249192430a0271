# "Rotor B": a different spindle (16.2 kg, thicker and longer shaft, heavier tool holder, rear
# bearing 800 N). recipes/examples/make_examples.py writes its high-order model as the plain
# state-space file examples/own_plant.npz that recipes/own_spindle_file.yaml starts from, as a
# user's own plant would arrive (`make rotor-b`).
name: rotor-b-fe
plant:
  source: bench
  rotor:
    segments:
      - {length_m: 0.055, diameter_m: 0.034}
      - {length_m: 0.092, diameter_m: 0.056}
      - {length_m: 0.20, diameter_m: 0.072}
      - {length_m: 0.092, diameter_m: 0.056}
      - {length_m: 0.044, diameter_m: 0.034}
    disks:
      - {name: tool_holder, position_m: 0.0, mass_kg: 1.2, ip_kgm2: 2.4e-3, id_kgm2: 1.8e-3}
      - {name: front_bearing_rotor, position_m: 0.101, mass_kg: 0.7, ip_kgm2: 7.0e-4, id_kgm2: 5.0e-4}
      - {name: motor_rotor, position_m: 0.247, mass_kg: 3.0, ip_kgm2: 3.0e-3, id_kgm2: 3.6e-3}
      - {name: rear_bearing_rotor, position_m: 0.393, mass_kg: 0.6, ip_kgm2: 6.0e-4, id_kgm2: 4.2e-4}
    n_modes_per_plane: 16
  front_bearing: {position_m: 0.101, capacity_n: 1600.0}
  rear_bearing: {position_m: 0.393, capacity_n: 800.0}
  sensors: {positions_m: [0.0, 0.483]}
  touchdown: {positions_m: [0.101, 0.393]}
  speeds_hz: [0.0]
experiment:
  pid:
    front: {kp_v_per_um: 0.015, ki_v_per_um_s: 0.3, kd_v_s_per_um: 2.0e-5, derivative_lowpass_hz: 300.0}
    rear:  {kp_v_per_um: 0.015, ki_v_per_um_s: 0.3, kd_v_s_per_um: 2.0e-5, derivative_lowpass_hz: 300.0}
verify:
  scenarios: []
