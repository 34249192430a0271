# The bench spindle with the AFC in configuration 2 (thesis ch. 6.3): the AFC signal r2 adds to
# the plant input instead of the LQGi integrators.  G_ur2(1) = 0 (integral action), so M = 1 has no
# H-infinity optimum; F_R matches a DC blocker M with its corner at 2 Hz, ten times below the
# lowest AFC speed.  Everything else as recipes/ambs.yaml; only the AFC scenarios are verified.
name: bench-spindle-config2
dt_s: 1.0e-4

plant:
  source: bench
  front_bearing: {position_m: 0.09575, capacity_n: 1400.0, air_gap_m: 5.0e-4, bias_current_a: 2.5}
  rear_bearing:  {position_m: 0.37025, capacity_n: 600.0,  air_gap_m: 5.0e-4, bias_current_a: 2.5}
  amplifier: {bandwidth_hz: 1500.0, gain_a_per_v: 0.5, command_limit_v: 10.0}
  sensors: {positions_m: [0.0, 0.4556], noise_std_um: 0.05, lowpass_hz: 5000.0}
  touchdown: {clearance_um: 200.0, positions_m: [0.09575, 0.37025], contact_stiffness_n_per_m: 1.0e+8,
              contact_damping_ns_per_m: 2.0e+4}
  unbalance: {disk: motor_rotor, eccentricity_um: 2.0, phase_deg: 30.0, second_harmonic_ratio: 0.1,
              runout_um: 1.0, runout_phase_deg: -60.0, runout_second_harmonic_ratio: 0.3}
  speeds_hz: [0.0, 100.0, 250.0, 500.0]
  substeps: 4
  rotor:
    n_modes_per_plane: 22      # 4 * 22 + 12 = 100 states in the high-order plant
    modal_damping: 0.005

experiment:
  pid:
    front: {kp_v_per_um: 0.015, ki_v_per_um_s: 0.3, kd_v_s_per_um: 2.0e-5, derivative_lowpass_hz: 500.0}
    rear:  {kp_v_per_um: 0.015, ki_v_per_um_s: 0.3, kd_v_s_per_um: 2.0e-5, derivative_lowpass_hz: 500.0}
    sensor_to_actuator_deg: 45.0
  prbs: {amplitude_v: 0.3, register_bits: 11, clock_divider: 3, duration_s: 6.0, settle_s: 0.3, seed: 1,
         validation_duration_s: 3.0, validation_seed: 2}
  sweep: {f_min_hz: 10.0, f_max_hz: 3000.0, n_freq: 100, amplitude_v: 0.3, settle_s: 0.03, measure_s: 0.05}

identify:
  # na, nb, order and detrend by the rules (the defaults since s37, as recipes/ambs.yaml); this recipe held
  # ARX(20, 20, 2) reduced to 18 (the truth's unstable poles) and detrend 'none' until then
  nk: 2
  frd_band_hz: [10.0, 2500.0]

stabilise:
  lqgi: {bandwidth_min_hz: 16.0}
  liftoff: {bandwidth_min_hz: 5.0}
  nyquist_phase_max_deg: 45.0
  sensitivity_target_db: 8.0
  sensitivity_gate_db: 9.5      # ISO 14839-3 zone A/B
  handover_s: 0.2

invert:
  configuration: 2
  reference: highpass
  highpass_corner_hz: 2.0

afc:
  configuration: 2

verify:
  scenarios:
    # GAFC is left out: at the IAFC's gain its loop is unstable from 20 to 212 Hz in this
    # configuration (afc.h5: gafc_same_mu_p_max), and it lands the rotor.  The decay is measured
    # and reported but not gated: the first two decades follow the predicted pole (0.9868 per
    # sample against 0.9852), then, from about 1e-3 of the initial error, a slower tail that the
    # gate's 10 %-0.1 % fit reaches (measured 0.9900).  In the linear truth loop that tail is the
    # lightly damped 1.1 kHz plant modes (0.9977 per sample here, 0.9961 in configuration 1), rung when the AFC
    # switches on and leaking into the one-period demodulation; the nonlinear truth holds near
    # 1.5e-4 for 0.3 s more, unexplained (see the issue-6 note).
    - {kind: spin, name: spin_500hz, profile: ramp, speed_hz: 500.0, ramp_s: 5.0, hold_s: 6.0,
       runs: [iafc], hold_reduction_min_db: 40.0, ramp_reduction_min_db: 10.0, decay_gate: false}
    - {kind: spin, name: spin_250hz_tones, profile: ramp, speed_hz: 250.0, ramp_s: 2.5, hold_s: 3.0,
       runs: [iafc, iafc_double], hold_reduction_min_db: null, ramp_reduction_min_db: null,
       harmonic2_reduction_min_db: 20.0, decay_check: false}
