"""runtime.run_independent hands each task's arguments to its function as they are (issue 19): not
walked by dask (dataclasses, lists and tuples of them arrive with their types), the same results
on two forked workers as one after the other, in order."""
from dataclasses import dataclass

import numpy as np
import pytest

from ambdesign import runtime


@dataclass
class Leaf:
    a: np.ndarray
    kids: list


def _tree(d):
    return Leaf(np.arange(3.0) + d, [_tree(d - 1) for _ in range(3)] if d else [])


def _describe(tree, pair, scale):
    """Types and a checksum of what arrived: a walk by dask would rebuild the containers."""
    def total(t):
        return float(t.a.sum()) + sum(total(k) for k in t.kids)
    return type(tree).__name__, type(pair).__name__, type(pair[0]).__name__, scale * total(tree)


def test_forked_same_as_serial_with_structured_arguments(monkeypatch):
    if not runtime.can_fork():
        pytest.skip("forking is unsafe here")
    import importlib

    dd = importlib.import_module("dask.delayed")  # the module (dask.delayed the name is its function)
    tasks = [(_describe, (_tree(4), (_tree(1), 2), s)) for s in (1.0, 2.0, 3.0)]
    serial = runtime.run_independent(tasks, workers=1)
    walked = []
    unpack = dd.unpack_collections
    monkeypatch.setattr(dd, "unpack_collections", lambda e, **k: walked.append(type(e)) or unpack(e, **k))
    forked = runtime.run_independent(tasks, workers=2)
    assert forked == serial
    assert serial[0][:3] == ("Leaf", "tuple", "Leaf")
    assert Leaf not in walked  # the arguments were not walked
