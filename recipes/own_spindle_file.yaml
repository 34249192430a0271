# Your own spindle, from files: a discrete 4x4 plant model and the controller that levitates the
# rotor today (see README, "Your own spindle"). The example files come from
# recipes/examples/make_examples.py. With a plant file there is no nonlinear truth to verify on.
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
identify: {na: 20, nb: 20, nk: 2, order: 18}
verify:
  scenarios: []
