# Your own spindle, from files: a discrete 4x4 plant model and the controller that levitates the
# rotor today (see README, "Your own spindle"). The example files come from
# recipes/examples/make_examples.py. With a plant file there is no nonlinear truth: verify runs the
# bench's scenarios that are linear (fault, healthy, dobc) on the file's model and reports the others
# (lift from the touchdown bearings, step force, spin) as not applicable, with the reason.
name: own-spindle-file
dt_s: 1.0e-4
plant:
  source: file
  path: examples/own_plant.npz       # A, B, C, D, dt (u1..u4 in V -> y1..y4 in um)
  noise_std_um: 0.05                 # sensor noise added in the simulated experiments
experiment:
  controller:
    kind: file
    path: examples/own_controller.npz
    input: measurement               # the file computes u = K y (an error-input file: error)
  prbs: {amplitude_v: 0.3, clock_divider: 3, duration_s: 6.0, validation_duration_s: 3.0}
  sweep: {f_min_hz: 10.0, f_max_hz: 3000.0, n_freq: 100}
# identify: the orders by the rules on the records (na, nb, order auto, the defaults since s37; held at
# ARX(20, 20, 2) reduced to 18, the bench's truth-chosen orders, until then)
# invert.dobc.weights: auto (the default since s37). On a plant file (no model at speed) the weight rule's
# at-speed figure is NaN, and WeightChoice.metrics (ambdesign/invert/weights.py) leaves it out (until s38 the stage
# refused to write invert.h5 there, exit 2); the rule picks peak 160, third-order W_u from 133 Hz (21.8 dB
# predicted) and all 28 gates pass, where the former fixed weights on the
# rules' 20-state model predict 19.7 dB and fail both DOBC gates (19.76 / 17.06 dB; measured in s37)
verify:
  scenarios:
    - {kind: levitate, name: levitate, lift_s: 0.3, hold_s: 2.0, centre_tolerance_um: 5.0}
    - {kind: liftoff_lqgi, name: liftoff_lqgi, lift_s: 0.3, settle_s: 0.3, hold_s: 1.5, steady_error_um: 1.0}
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
    - {kind: healthy, name: healthy, duration_s: 10.0}
    # thesis ch. 6.4: unbalance and runout, output noise 0.5 um, LQGi alone against the AFCs
    - {kind: spin, name: spin_500hz, profile: ramp, speed_hz: 500.0, ramp_s: 5.0, hold_s: 6.0,
       runs: [gafc_mm, gafc_fx, iafc], hold_reduction_min_db: 40.0, ramp_reduction_min_db: 10.0}
    - {kind: spin, name: spin_250hz_tones, profile: ramp, speed_hz: 250.0, ramp_s: 2.5, hold_s: 3.0,
       runs: [iafc, iafc_double], hold_reduction_min_db: null, ramp_reduction_min_db: null,
       harmonic2_reduction_min_db: 20.0, decay_check: false}
    - {kind: spin, name: gafc_realisations, profile: constant, speed_hz: 500.0, hold_s: 2.0, afc_on_s: 0.1,
       runs: [gafc_mm_normalised, gafc_fx_normalised], hold_reduction_min_db: null, ramp_reduction_min_db: null,
       all_runs_reduction_min_db: 20.0, decay_check: false}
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
