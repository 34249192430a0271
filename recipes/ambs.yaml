# The bench spindle of thesis ch. 2 (defaults of ambdesign.recipe spelled out where a user
# would most likely change them). Units are in the key names.
name: bench-spindle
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
  # na, nb, order and detrend by the rules on rig-visible data (the defaults since s37, issue 14;
  # ambdesign/identify/order.py: validation fit, FRD error against the sweep, Hankel singular value gaps): here
  # ARX(15, 15, 2), realised 64 states, reduced to 20, on the linearly detrended records. This recipe held
  # ARX(20, 20, 2) reduced to 18 (chosen on the truth's unstable poles) and detrend 'none' until session s36, when
  # the chain on the rules passed all 78 verify gates
  nk: 2
  frd_band_hz: [10.0, 2500.0]

stabilise:
  lqgi: {bandwidth_min_hz: 16.0}
  liftoff: {bandwidth_min_hz: 5.0}
  # mode_shift_fraction (default 'auto') reads each bending mode's drift off the models identified at 0 and 500 Hz
  # (ambdesign/stabilise/drift.py); it was held at 0.1 (the bench's drift read off the truth) until s36
  nyquist_phase_max_deg: 45.0
  sensitivity_target_db: 8.0
  sensitivity_gate_db: 9.5      # ISO 14839-3 zone A/B
  handover_s: 0.2

# invert: the DOBC's weights by the rule on rig-visible data (invert.dobc.weights auto, the default since s37;
# ambdesign/invert/weights.py): the largest predicted tone reduction (eq. 4.17 on the model) among the 54 settings
# whose frozen-alpha loop is stable on the model and the model at speed and whose FRD-residual small-gain index is
# below 1 around both. The former fixed weights (peak 40, second-order W_u from 150 Hz) fail that index around the
# model at speed (2.83 at 956 Hz; 0.86 around the model). The rule picks peak 80 with a fourth-order W_u from
# 252 Hz (0.25 f1): predicted 23.5 dB at the tones against the 20 dB gate

verify:
  scenarios:
    - {kind: levitate, name: levitate, lift_s: 0.3, hold_s: 2.0, centre_tolerance_um: 5.0}
    - {kind: liftoff_lqgi, name: liftoff_lqgi, lift_s: 0.3, settle_s: 0.3, hold_s: 1.5, steady_error_um: 1.0,
       overshoot_fraction: 0.1, handover_transient_max_fraction: 0.025}
    - {kind: step_force, name: step_force, axis: 1, force_n: 50.0, step_at_s: 0.2, duration_s: 1.5,
       settle_band_um: 1.0, steady_error_um: 0.5, settling_time_max_s: 0.5}
    # thesis ch. 3.4: faults on the actuator channels with the LQGi holding the rotor
    - {kind: fault, name: fault_case1_ideal, plant: model, onset_s: 0.5, duration_s: 2.0,
       direct_uio_nrmse_max: 0.01, direct_uio_expected: exists}
    - {kind: fault, name: fault_case1_robust, plant: truth, onset_s: 0.5, duration_s: 2.0,
       gtdf_nrmse_max: 0.2, gtdf_better_than_direct: true}
    - kind: fault
      name: fault_case2
      plant: truth
      onset_s: 0.5
      duration_s: 2.0
      gtdf_nrmse_max: 0.3
      direct_uio_expected: absent
      faults:
        - {channel: 1, tones_hz: [4.0, 13.0], amplitude_v: [0.2, 0.1]}
        - {channel: 2, tones_hz: [7.0, 23.0], amplitude_v: [0.15, 0.1]}
        - {channel: 3, tones_hz: [5.0, 17.0], amplitude_v: [0.1, 0.05]}
        - {channel: 4, tones_hz: [9.0, 29.0], amplitude_v: [0.1, 0.05]}
    # the standstill case (seed 32, 40 s): a fault-free record at rest, as the calibration record (seed 21) is made
    - {kind: healthy, name: healthy, duration_s: 40.0}
    # issue 18: 60 s at 500 Hz with the plant's unbalance and runout, another seed than the calibration record's (21);
    # spun up beforehand, the decision armed 0.95 s later (the DC tracker's settling after a start on a spinning rotor);
    # the decision reads the residual through the 1x/2x speed-tracking notches and the DC tracker (detect.decision
    # notch_*, ambdesign/detect/notch.py)
    - {kind: healthy, name: healthy_500hz, duration_s: 60.0, speed_hz: 500.0, profile: constant, seed: 34}
    # the same faults at 500 Hz: isolated with the standstill delays through the notches (the estimates also read the
    # unbalance force, an input disturbance too, so their NRMSE is reported, not gated; case 1's isolation at speed is
    # not listed: its residuals 3 and 4 reach 1.5 and 1.2 thresholds there on the bench, see issue 18's note)
    - kind: fault
      name: fault_case2_500hz
      plant: truth
      speed_hz: 500.0
      onset_s: 2.5             # after the arming at speed: arm_s (rule, 0.037 s) + six DC-tracker time constants: 1.95 s
      duration_s: 4.0
      direct_uio_expected: absent
      faults:
        - {channel: 1, tones_hz: [4.0, 13.0], amplitude_v: [0.2, 0.1]}
        - {channel: 2, tones_hz: [7.0, 23.0], amplitude_v: [0.15, 0.1]}
        - {channel: 3, tones_hz: [5.0, 17.0], amplitude_v: [0.1, 0.05]}
        - {channel: 4, tones_hz: [9.0, 29.0], amplitude_v: [0.1, 0.05]}
    # thesis ch. 6.4: unbalance and runout, output noise 0.5 um, LQGi alone against the AFCs
    - {kind: spin, name: spin_500hz, profile: ramp, speed_hz: 500.0, ramp_s: 5.0, hold_s: 6.0,
       runs: [iafc], hold_reduction_min_db: 40.0, ramp_reduction_min_db: 10.0}
    - {kind: spin, name: spin_250hz_tones, profile: ramp, speed_hz: 250.0, ramp_s: 2.5, hold_s: 3.0,
       runs: [iafc, iafc_double], hold_reduction_min_db: null, ramp_reduction_min_db: 10.0,
       harmonic2_reduction_min_db: 20.0, decay_check: false}
    # the GAFC forms of ch. 6.2 (6.14, 6.16, 6.13) and the pseudo-gradient (6.10), each against Theorem 3's loop:
    # the GAFC decays within a factor 1.25 of its predicted AFC modes; the pseudo-gradient violates Theorem 3 at 500 Hz
    # (min Re lambda(G_k) < 0) and is expected to diverge (reported, not failed, when it does)
    - {kind: spin, name: gafc_realisations, profile: constant, speed_hz: 500.0, hold_s: 2.0, afc_on_s: 0.1,
       runs: [gafc_mm_normalised, gafc_fx_normalised, gafc_regressor_normalised, pseudo_gradient_normalised, iafc],
       hold_reduction_min_db: null, ramp_reduction_min_db: null, all_runs_reduction_min_db: 20.0, decay_check: false}
    # thesis ch. 4.5: integrated DOBC and fault detection against LQGi alone (Figs. 4.10, 4.11)
    - kind: dobc
      name: dobc_20hz
      disturbances:
        - {channel: 1, freq_hz: 20.0, amplitude_v: 0.2}
        - {channel: 2, freq_hz: 20.0, amplitude_v: 0.2}
    - kind: dobc
      name: dobc_80_40hz
      disturbances:
        - {channel: 1, freq_hz: 80.0, amplitude_v: 0.2}
        - {channel: 2, freq_hz: 80.0, amplitude_v: 0.2}
        - {channel: 3, freq_hz: 40.0, amplitude_v: 0.1}
        - {channel: 4, freq_hz: 40.0, amplitude_v: 0.1}
