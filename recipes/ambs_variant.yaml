# A variant of the bench spindle the designs were not tuned on: bearings 25 % weaker (capacity,
# hence negative stiffness and force-current gain, x0.75) and a softer shaft (Young's modulus
# x0.81, so every bending mode about 10 % lower), with the bench's full scenario list (issue 18: every
# scenario on the bench AND its variant; CI runs it, issue 14).
# spin_500hz's decay gate compares the measured IAFC rate with the design's prediction from the sweep FRD
# (the loop's value and slope at the tone, ambdesign.afc.design.frd_pole_at_speed): the identified models
# overstate |P| at 500 Hz by 9-34 % here (rear channels 1.98 against the sweep's 1.49) and predicted 0.9620
# per sample against 0.9739 measured (rate error 0.32); the sweep's prediction is 0.97252 (0.05).
# The DOBC's weights and every other tuning come from the rules on rig-visible data, the recipe defaults
# (issue 14); the identification orders and the bending-mode drift are HELD below as until s37 (ARX(20, 20, 2)
# reduced to 18, chosen on the truth's unstable poles; mode_shift_fraction 0.1, the bench's drift), for CI's time
# only. What the rules do on this spindle, measured with every key on its rule (identify na/nb/order auto,
# stabilise.mode_shift_fraction auto):
# On the rules (s38, main 86eecb7 + these defaults) the rules choose ARX(15, 15, 2) -> 64 states -> 26 (FRD error
# 0.048 median over 850-1150 Hz against 0.264 for the held 18-state model) and per-mode drift 9.7 % at most, and all
# 78 verify gates pass, the DOBC at standstill only (speed schedule identified_speeds): peak 80, third-order W_u from
# 224 Hz, predicted 34.17 dB, measured 34.18 (dobc_20hz) / 38.08 dB (dobc_80_40hz) against the 20 dB gate. At speed
# no setting passes at 20 dB: the best passing the checks on the model identified at 500 Hz predicts 17.07 dB (tier 2),
# so invert.h5 declares the DOBC unavailable above 0 Hz (dobc_speed_max_hz 0; it was valid to 500 Hz with the held
# model). Why: the sweep point at 1000 Hz sits on the first bending mode (FRD residual 4.66 um/V against 0.18 at
# 940 Hz and 0.55 at 1060 Hz); the LQGi alone exceeds 1 on the FRD-residual small-gain index there (1.18 around the
# model, 1.46 around the model at speed; 0.37 / 0.69 with the held model), and every setting predicting 17 dB or more
# is refused on that set around the model at speed, also where the LQGi's own index is below 1 (992 Hz: the LQGi 0.94,
# the settings 1.00-5.7), or its frozen-alpha loop is unstable on the model at speed (775-813 Hz). Measured in s38
# (dflt14): letting the DOBC reach the LQGi's own index everywhere (1.46) admits nothing above 9.0 dB in tier 1, and
# the FRD increment index on the sweep shifted by the models' speed change (P_frd + P_speed - P), in place of that
# set, 19.0 dB (tier 1; three settings at 20.6-21.1 dB miss it at 1.001-1.007, 800 Hz, the model at speed's split mode).
name: bench-spindle-variant
dt_s: 1.0e-4

plant:
  source: bench
  front_bearing: {position_m: 0.09575, capacity_n: 1050.0, air_gap_m: 5.0e-4, bias_current_a: 2.5}
  rear_bearing:  {position_m: 0.37025, capacity_n: 450.0,  air_gap_m: 5.0e-4, bias_current_a: 2.5}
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
    youngs_modulus_pa: 1.701e+11

experiment:
  pid:
    front: {kp_v_per_um: 0.015, ki_v_per_um_s: 0.3, kd_v_s_per_um: 2.0e-5, derivative_lowpass_hz: 500.0}
    rear:  {kp_v_per_um: 0.015, ki_v_per_um_s: 0.3, kd_v_s_per_um: 2.0e-5, derivative_lowpass_hz: 500.0}
    sensor_to_actuator_deg: 45.0
  prbs: {amplitude_v: 0.3, register_bits: 11, clock_divider: 3, duration_s: 6.0, settle_s: 0.3, seed: 1,
         validation_duration_s: 3.0, validation_seed: 2}
  sweep: {f_min_hz: 10.0, f_max_hz: 3000.0, n_freq: 100, amplitude_v: 0.3, settle_s: 0.03, measure_s: 0.05}

identify:
  # HELD against the rule (issue 14), for CI's time, not for a result: on the rules' 26-state model (see the top) every
  # gate passes (78/78, s38) but the DOBC weight rule's at-speed search and its standstill fallback cost invert 143 s
  # wall (26 s on this 18-state model), which CI's 25-minute budget on two cores does not hold beside the other plants
  # (s37's CI: 1382 s). ARX(20, 20, 2) reduced to 18 as until s37; drop these three keys once invert's DOBC search is
  # cheaper (issue 19). tests/test_recipe_defaults.HELD lists them.
  na: 20
  nb: 20
  nk: 2
  order: 18
  frd_band_hz: [10.0, 2500.0]

stabilise:
  lqgi: {bandwidth_min_hz: 16.0}
  liftoff: {bandwidth_min_hz: 5.0}
  # HELD with the orders above (as until s37): on the held 18-state model the drift rule ('auto') read 8.7 % and that
  # LQGi moved spin_500hz's IAFC decay 14.6 % off its prediction (gate 10 %, s36); on the rules' 26-state model 'auto'
  # passes (decay rate error 0.0086, s38)
  mode_shift_fraction: 0.1
  nyquist_phase_max_deg: 45.0
  sensitivity_target_db: 8.0
  sensitivity_gate_db: 9.5      # ISO 14839-3 zone A/B
  handover_s: 0.2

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
      onset_s: 2.5             # after the arming at speed: arm_s (rule, 0.010 s) + six DC-tracker time constants: 1.92 s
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
