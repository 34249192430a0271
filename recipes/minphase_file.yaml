# A plant where the thesis's virtual-plant UIO exists (issue 18): four coupled masses with negative
# stiffness (unstable, like an AMB), collocated, relative-degree-one fault paths whose zeros sit at
# s = -1/tau (minimum phase); `python tests/minphase_plant.py` writes the two files. With
# detect.estimator.kind auto the detect stage takes the UIO (3.27-3.34) on every filter, as
# condition (3.30) holds on the identified model.
#
# What it shows (fault case 1, NRMSE of f_hat_1 / f_hat_2): on the identified model the exact
# inverse is better than the H2 estimator (0.023 / 0.025 against 0.075 / 0.100 with
# detect.estimator.kind h2_fixed_lag); on the file's plant, 10 % away in its unstable poles, it is
# not robust (2.41 / 3.37 against 0.071 / 0.082), the thesis's point against exact inversion
# (ch. 3.4.1). The truth scenario reports the NRMSE without a gate for that reason.
name: minphase-file
dt_s: 1.0e-4
plant:
  source: file
  path: examples/minphase_plant.npz
  noise_std_um: 0.05
experiment:
  controller:
    kind: file
    path: examples/minphase_controller.npz
    input: measurement
  prbs: {amplitude_v: 0.3, clock_divider: 3, duration_s: 6.0, validation_duration_s: 3.0}
  sweep: {f_min_hz: 10.0, f_max_hz: 3000.0, n_freq: 100}
identify: {na: 20, nb: 20, nk: 1, order: 8}
verify:
  scenarios:
    - {kind: healthy, name: healthy, duration_s: 5.0}
    # the faults of thesis case 1, estimated by the virtual-plant UIOs: on the file's plant, then on the model
    - {kind: fault, name: fault_case1, plant: truth, onset_s: 0.5, duration_s: 2.0, gtdf_nrmse_max: null}
    - {kind: fault, name: fault_case1_model, plant: model, onset_s: 0.5, duration_s: 2.0, gtdf_nrmse_max: 0.05}
