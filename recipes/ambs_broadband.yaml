# issue 18: the bench spindle (recipes/ambs.yaml, every section but invert.dobc and verify the same, so
# the plant ... detect artefacts are shared) with the broadband DOBC of thesis ch. 4.4.1 (low-pass
# m(z) over invert.dobc.band_hz, high-pass w(z) up to the identified model's first flexible mode) and
# dobc scenarios at frequencies the design was not told about: a 55 Hz tone and 10-100 Hz noise.
name: bench-spindle-broadband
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
  # ARX(20, 20, 2) realised (84 states) and reduced to 18: the fewest states that place the
  # unstable poles within 10 % and keep both bending modes in both planes
  # (benchmarks/compare_identify.py)
  na: 20
  nb: 20
  nk: 2
  order: 18
  frd_band_hz: [10.0, 2500.0]

stabilise:
  lqgi: {bandwidth_min_hz: 16.0}
  liftoff: {bandwidth_min_hz: 5.0}
  # 'auto' (the default) reads the drift off the models identified at 0 and 500 Hz: 8.7 % here, and that LQGi
  # moves spin_500hz's IAFC decay 14.6 % off its prediction (gate 10 %); held at 0.1 until that check is fixed
  mode_shift_fraction: 0.1
  nyquist_phase_max_deg: 45.0
  sensitivity_target_db: 8.0
  sensitivity_gate_db: 9.5      # ISO 14839-3 zone A/B
  handover_s: 0.2

invert:
  dobc:
    weighting: broadband     # corners from band_hz and the model's first flexible mode (invert.h5 dobc_*_hz)
    band_hz: [10.0, 100.0]
    # the in-band level of m(z): 80 passes the frozen-alpha gate on the model at speed and the truth at
    # 500 Hz with a factor 2 to spare (160 fails it); orders 4 (the defaults): w(z) from 200 Hz to the
    # 1100 Hz first flexible mode, a 915x rise, enough for the gyroscopic split of that mode at speed
    peak: 80.0
    # held: the fixed in-band level above (80 was checked on the truth at 500 Hz, so it is not a rule) while the
    # schema default is the rule (weights auto since s37); this recipe, its held identify orders and mode shift
    # were not re-run on the rules in s37 (not in CI; tests/test_dobc_broadband.py runs it as shipped)
    weights: fixed

verify:
  scenarios:
    # reduction_min_db: the requirement (10 dB: a disturbance anywhere in the band cut to a third);
    # model_error (default 0.05): the measured reduction within 20 log10(1 + 0.05 / a) dB of eq. 4.17's prediction
    - kind: dobc
      name: dobc_55hz
      reduction_min_db: 10.0
      disturbances:
        - {channel: 1, freq_hz: 55.0, amplitude_v: 0.2}
        - {channel: 2, freq_hz: 55.0, amplitude_v: 0.2}
    - kind: dobc
      name: dobc_band_noise
      reduction_min_db: 10.0
      duration_s: 3.0
      score_window_s: 2.0
      disturbances:
        - {channel: 1, kind: band_noise, band_hz: [10.0, 100.0], amplitude_v: 0.1}
        - {channel: 3, kind: band_noise, band_hz: [10.0, 100.0], amplitude_v: 0.1}
    # the design tones of recipes/ambs.yaml, for the comparison with the tones design
    - kind: dobc
      name: dobc_20hz
      reduction_min_db: 10.0
      disturbances:
        - {channel: 1, freq_hz: 20.0, amplitude_v: 0.2}
        - {channel: 2, freq_hz: 20.0, amplitude_v: 0.2}
    - kind: dobc
      name: dobc_80_40hz
      reduction_min_db: 10.0
      disturbances:
        - {channel: 1, freq_hz: 80.0, amplitude_v: 0.2}
        - {channel: 2, freq_hz: 80.0, amplitude_v: 0.2}
        - {channel: 3, freq_hz: 40.0, amplitude_v: 0.1}
        - {channel: 4, freq_hz: 40.0, amplitude_v: 0.1}
