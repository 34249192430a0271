"""The cost cuts of the contact-constrained lift-off search (issue 19), each against the code path
it replaces: the search from the weight search's own draws (``drawn``) and with its polishes on
worker processes returns the record of the search that draws and scores them again in one process,
bit for bit; the contact loop gain's controller response (:func:`ambdesign.stabilise.touchdown._response`,
slycot's TB05AD called directly) is python-control's ``K(z)`` bit for bit, and falls back to it at
a pole."""

import control as ct
import numpy as np
import pytest

from ambdesign.stabilise import search as S
from ambdesign.stabilise import touchdown as td
from test_touchdown_search import SPEC, bench  # noqa: F401  (the small recipe's design set, a fixture)


def _record(cs):
    return (cs.kappa, cs.peak_hz, cs.evals, cs.admissible_random, cs.feasible_random,
            None if cs.best is None else (cs.best.score, tuple(cs.best.lg), cs.best.lqgi.controller.A.tobytes()))


@pytest.mark.parametrize("workers", [1, 2])
def test_contact_search_from_the_weight_search_draws_is_the_search_that_draws_again(bench, workers):  # noqa: F811
    """The limit between the draws' gains, so that it binds and the polish is steered: the search
    given :func:`search`'s candidates (1 or 2 workers) returns what it returns drawing and scoring
    the same stream itself in one process, to the bit."""
    ds, cm = bench
    kof = lambda K: td.contact_loop_gain(K, cm, ds.dt, refine=True)  # noqa: E731
    spec = SPEC.model_copy(update={"n_polish": 2})
    _, cands = S.search(ds, spec, 5.0)
    assert sorted(c.draw for c in cands) == list(range(spec.n_random))
    ks = sorted(kof(c.lqgi.controller)[0] for c in cands if c.feasible)
    kmax = 0.5 * (ks[len(ks) // 2 - 1] + ks[len(ks) // 2])
    ref = S.search_contact(ds, spec, 5.0, kof, kappa_max=kmax, workers=1)
    new = S.search_contact(ds, spec, 5.0, kof, kappa_max=kmax, drawn=cands, workers=workers)
    assert ref.best is not None and ref.evals > spec.n_random
    assert _record(new) == _record(ref)


def test_contact_search_refuses_draws_of_another_search(bench):  # noqa: F811
    """Candidates without the first round's draws (here: one missing) are refused, not half used."""
    ds, cm = bench
    _, cands = S.search(ds, SPEC, 5.0)
    with pytest.raises(ValueError, match="first round"):
        S.search_contact(ds, SPEC, 5.0, lambda K: (0.0, 0.0), drawn=cands[1:], workers=1)


def test_response_is_python_control_bit_for_bit():
    """A random stable 12-state 4x4 controller with a feedthrough, 500 points on the unit circle:
    the same array as ``K(z)``; at a point on a pole TB05AD reports it and python-control's own
    evaluation is returned (the same as ``K(z)`` there too)."""
    rng = np.random.default_rng(3)
    A = rng.standard_normal((12, 12))
    A *= 0.9 / np.max(np.abs(np.linalg.eigvals(A)))
    K = ct.ss(A, rng.standard_normal((12, 4)), rng.standard_normal((4, 12)), rng.standard_normal((4, 4)), 1e-4)
    z = np.exp(1j * np.linspace(0.01, 3.1, 500))
    np.testing.assert_array_equal(td._response(K, z), np.asarray(K(z)))
    # a real pole of a diagonal controller hit exactly: TB05AD's info 2, the fallback
    K2 = ct.ss(np.diag([0.5, -0.3]), np.eye(2), np.eye(2), np.zeros((2, 2)), 1e-4)
    zz = np.array([0.9 + 0j, 0.5 + 0j, -0.1 + 0j])
    with np.errstate(all="ignore"):
        got, want = td._response(K2, zz), np.asarray(K2(zz, warn_infinite=False))
    np.testing.assert_array_equal(got, want)
