"""A zoo of AMB spindles nobody tuned the chain to (issue 13).

- :mod:`ambdesign.zoo.generator`: a seeded parametric generator of spindles as finite-element
  rotors (``plant: {source: fe}``), each checked on the linear plant the plant stage builds.
- :mod:`ambdesign.zoo.commission`: the first, decentralised per-axis chain controller that
  levitates a spindle, designed from its FE plant alone (``amb commission``).

``zoo_command`` and ``commission_command`` are the bodies of ``amb zoo`` and ``amb commission``.
"""

from __future__ import annotations

from pathlib import Path


def zoo_command(n: int, seed: int, out: Path) -> list[Path]:
    """``amb zoo --n N --seed S --out DIR``: N generated spindles, each commissioned; returns the
    recipe paths (DIR/zoo-sS-III.yaml, with the FE rotor .npz and a .params.json beside each)."""
    from .commission import commission_command
    from .generator import generate

    paths = generate(n, seed, Path(out))
    for p in paths:
        commission_command(p, None)
    return paths


def commission_command(recipe: Path, out: Path | None = None) -> Path:
    """``amb commission RECIPE [--out FILE]``: see :func:`ambdesign.zoo.commission.commission_command`."""
    from .commission import commission_command as _cc

    return _cc(Path(recipe), None if out is None else Path(out))
