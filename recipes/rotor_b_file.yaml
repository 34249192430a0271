# Rotor B as a user's plant file (written by `amb plant recipes/rotor_b_fe.yaml --out
# artefacts/rotor_b_fe`), with the PID that levitates it today. identify -> stabilise run on it
# unchanged; there is no nonlinear truth plant, so no verify scenarios.
name: rotor-b-file
plant:
  source: file
  path: ../artefacts/rotor_b_fe/plant.h5
  system: truth_0hz
  noise_std_um: 0.05
experiment:
  pid:
    front: {kp_v_per_um: 0.015, ki_v_per_um_s: 0.3, kd_v_s_per_um: 2.0e-5, derivative_lowpass_hz: 300.0}
    rear:  {kp_v_per_um: 0.015, ki_v_per_um_s: 0.3, kd_v_s_per_um: 2.0e-5, derivative_lowpass_hz: 300.0}
verify:
  scenarios: []
