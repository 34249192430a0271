"""Writes the example data files of the "Your own spindle" guide (README):

- ``own_plant.npz``: a discrete 4x4 state space (A, B, C, D, dt) of rotor B, as a user's
  identified or FE-derived plant file would arrive;
- ``own_controller.npz``: the controller that levitates it today, a vendor-style decentralised
  PID in the measurement convention (u = K y), with the same keys;
- ``hard_rotor_fe.npz``: free-free FE matrices M, K, G and node positions z (per node
  [x, y, theta_x, theta_y]) of a rotor whose first bending mode has its node almost on the
  bearings.

    python recipes/examples/make_examples.py
"""

from pathlib import Path

import numpy as np

from ambdesign.bench.fe_import import full_matrices
from ambdesign.bench.pid import pid_controller
from ambdesign.bench.rotor import Disk, Segment, assemble
from ambdesign.bench.spindle import build_spindle
from ambdesign.recipe import load_recipe

HERE = Path(__file__).resolve().parent
DT = 1e-4


def main():
    r = load_recipe(HERE.parent / "rotor_b_fe.yaml")
    A, B, C, D = build_spindle(r.plant).discrete(0.0, DT)
    np.savez_compressed(HERE / "own_plant.npz", A=A, B=B[:, :4], C=C, D=D[:, :4], dt=DT)
    K = pid_controller(r.experiment.pid, DT)  # e -> u; store as u = K y
    np.savez_compressed(HERE / "own_controller.npz", A=K.A, B=-K.B, C=K.C, D=-K.D, dt=DT)
    segs = [Segment(0.07, 0.035), Segment(0.10, 0.055), Segment(0.26, 0.07), Segment(0.10, 0.055), Segment(0.07, 0.035)]
    disks = [Disk("tool", 0.0, 0.5, 1e-3, 8e-4), Disk("front_bearing", 0.12, 0.7, 7e-4, 5e-4),
             Disk("motor", 0.30, 3.5, 4e-3, 5e-3), Disk("rear_bearing", 0.48, 0.7, 7e-4, 5e-4)]
    fe = assemble(segs, disks, [0.0, 0.6, 0.12, 0.48], 210e9, 7850.0, 0.02)
    np.savez_compressed(HERE / "hard_rotor_fe.npz", **full_matrices(fe))


if __name__ == "__main__":
    main()
