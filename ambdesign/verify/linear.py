"""Verify on a linear plant file (``plant.source: file``): the user's own high-order model is the
plant every applicable scenario runs on, in place of the bench's nonlinear truth.

What runs.  The file's discrete (A, B, C, D) at the recipe's ``dt_s`` (the plant stage checks
that the file's dt equals it) in closed loop with the same controllers, detection bank, DOBC and
AFC as on the bench, with the conventions the plant stage's experiments use
(:func:`ambdesign.bench.experiments.truth_loop`): the command u (V) enters the file's inputs
directly, y = C x + D u plus white sensor noise of ``plant.noise_std_um`` (um rms) is what the
controller reads, and no delay, hold or amplifier model is added (the file's model already holds
whatever the user put in it: a file exported from plant.h5 carries the computation delay and the
zero-order hold).  The levitation operating point is x = 0, u = 0 (a linear model has no
gravity), which is also the operating point the detect stage records for a file plant.

Which scenario kinds.  Each kind declares it when it registers (``register(...,
linear_plant=True)`` or the reason it cannot run):

- ``fault`` (both ``plant: truth``, which here means the file's model, and ``plant: model``),
  ``healthy`` and ``dobc`` are linear closed loops and run on the file's model.  Their
  touchdown gates are left out (a linear model has no touchdown bearing to measure a gap at);
  every other gate is the bench's, with the recipe's limits.
- ``levitate`` and ``liftoff_lqgi`` lift the rotor from rest on the touchdown bearings: they need
  the touchdown contact and the nonlinear AMB force law, so they are *not applicable*.
- ``step_force`` pushes the levitated rotor with a force in N: the file maps the four commands
  u (V) to y (um) only and has no force input, so it is *not applicable*.
- ``spin``: the file gives one model, at standstill (the plant stage stores it as the truth at
  0 Hz); it has no speed dependence (gyroscopics), no unbalance force input and no runout model,
  so a spin scenario would have neither the plant at speed nor the disturbance it compensates.
  Spinning the standstill model under an invented synchronous disturbance would test the AFC on
  a plant that does not exist, so spin scenarios are *not applicable* on a file plant.

A scenario that is not applicable is recorded in ``verify.h5`` and ``verify.json`` with its
reason, has no gates, and counts neither as passed nor as failed (``verify.json``:
``"applicable": false``).  Every result on a file plant is labelled as computed on the file's
model (:func:`label`), never as a nonlinear truth.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

#: the truth label of the bench and FE plants
TRUTH_LABEL = "truth plant"


def label(path: str) -> str:
    """The label of results computed on the plant file ``path`` (figures, verify.json; the file
    name only, so a run reads the same on every machine)."""
    return f"plant file model {Path(path).name} (the user's linear model, not a nonlinear truth)"


def add_plant(d, plant, substeps: int, u: str, f: str, noise: str, speed: str, angle: str, y: str, i: str, gap: str,
              x0=None):
    """Add the plant block to the diagram ``d``: the bench's nonlinear :class:`Spindle` (inputs u,
    f, noise, speed, angle; outputs y, i, gap), or a linear plant ``(A, B, C, D)`` whose inputs
    are u (4) or [u, f] (8), with ``y`` = its output plus the noise signal and the currents ``i``
    and touchdown gaps ``gap`` not modelled (constant zeros), exactly as
    :func:`ambdesign.bench.experiments.truth_loop` simulates the plant stage's experiments."""
    from ..bench.spindle import Spindle

    if isinstance(plant, Spindle):
        d.spindle("plant", plant, substeps, dict(u=u, f=f, noise=noise, speed_hz=speed, angle=angle),
                  dict(y=y, i=i, gap=gap), x0=x0)
        return
    A, B, C, D = plant
    d.lti("plant", (A, B, C, D), [u, f] if B.shape[1] == 8 else [u], [f"{y}_clean"], x0=x0)
    d.gain("meas", np.hstack([np.eye(4), np.eye(4)]), [f"{y}_clean", noise], [y])
    d.constant(i, np.zeros(4))
    d.constant(gap, np.zeros(2))


def applicability(res) -> dict:
    """verify.json's fields of a scenario result: ``applicable``, and the reason when it is not."""
    return {"applicable": False, "reason": res.not_applicable} if res.not_applicable else {"applicable": True}
