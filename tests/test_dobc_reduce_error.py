"""A synthesised filter that passes the spectral-radius test but that SLICOT's balanced truncation
(AB09AD) finds not convergent is a failed synthesis (ValueError: the stage withholds that
setting and says why), not an internal error (exit 3): zoo-s0-001 on an 18-state model, s39."""

import control as ct
import numpy as np
import pytest
import slycot

from ambdesign.invert import dobc


def test_a_filter_ab09ad_refuses_is_a_failed_synthesis(monkeypatch):
    def refuse(sys, tol):
        raise slycot.exceptions.SlycotArithmeticError("\nThe state matrix A is not convergent", 1)

    monkeypatch.setattr(dobc, "reduce_stable", refuse)
    F = ct.ss(np.diag([0.999999, 0.5]), np.ones((2, 1)), np.ones((1, 2)), 0.0, 1e-4)
    with pytest.raises(ValueError, match=r"the bank's F_2 synthesised with a pole at the unit circle \(spectral radius "
                                         r"0\.999999000000.*not convergent"):
        dobc._reduced(F, "the bank's F_2", 1e-6)
    # an unstable filter is refused before the truncation, as before
    with pytest.raises(ValueError, match="synthesised unstable"):
        dobc._reduced(ct.ss(np.diag([1.01]), np.ones((1, 1)), np.ones((1, 1)), 0.0, 1e-4), "Q_0", 1e-6)


def test_the_orders_figure_draws_an_estimator_whose_synthesis_failed(tmp_path, monkeypatch):
    """After such a refusal of the bank (the Q_0 estimator chosen), invert's orders figure shows Q_0's
    bars and says the bank's synthesis failed (it raised KeyError / TypeError before, exit 3)."""
    from matplotlib import pyplot as plt

    from ambdesign.figures import invert as fig

    seen, real = {}, fig.tight_layout

    def keep(f, **kw):
        ax = f.axes[0]
        seen["labels"], seen["title"] = [t.get_text() for t in ax.get_xticklabels()], ax.get_title()
        return real(f, **kw)

    monkeypatch.setattr(fig, "tight_layout", keep)
    out = fig.dobc_orders(tmp_path / "orders.png", (40, 12), None, 18, "zoo")
    plt.close("all")
    assert out.is_file() and len(seen["labels"]) == 2 and "bank: synthesis failed" in seen["title"]
