"""Theorem 4 and Table 5.1: closed forms against brute-force roots of eq. 5.50."""

import functools
import json

import pytest
from typer.testing import CliRunner

from ambdesign.afc import theory as th
from ambdesign.cli import app


@pytest.fixture(scope="module", autouse=True)
def _root_loci_once():
    """Each root locus of eq. 5.50 computed once in the module (a function of (d, m) alone, no
    state): ``mu_opt_numeric`` starts from ``mu_max_numeric`` of the same (d, m), which the test
    has just computed, and ``table`` (the thesis table, ``amb afc-table``) recomputes both at
    delays the parametrised test covers; 6000 to 10000 ``np.roots`` each.  Module-scoped, so
    the module runs on one xdist worker (tests/conftest.py) and shares the memo."""
    mp = pytest.MonkeyPatch()
    for name in ("mu_max_numeric", "mu_opt_numeric"):
        mp.setattr(th, name, functools.lru_cache(maxsize=None)(getattr(th, name)))
    yield
    mp.undo()


@pytest.mark.parametrize("d", [1, 2, 3, 5, 10, 20])
@pytest.mark.parametrize("m", [1, 2])
def test_closed_forms_match_root_locus(d, m):
    # the stability bound is a root of a smooth function (brentq): agreement to 1e-12; the optimum
    # minimises a function with a kink at it (bounded search): measured agreement 4e-9
    assert th.mu_max_numeric(d, m) == pytest.approx(th.mu_max_closed(d, m), abs=1e-12)
    mo, po = th.mu_opt_numeric(d, m)
    assert mo == pytest.approx(th.mu_opt_closed(d, m), abs=1e-7)
    assert po == pytest.approx(th.p_opt_closed(d), abs=1e-7)


def test_optimum_is_a_double_real_root():
    # (5.53)/(5.54): at mu_o the polynomial zh^(d+1) - zh^d + mu_o has a double root at p_o
    for d in (1, 3, 10):
        mu, p = th.mu_opt_closed(d), th.p_opt_closed(d)
        f = p ** (d + 1) - p**d + mu
        df = (d + 1) * p**d - d * p ** (d - 1)
        assert abs(f) < 1e-12 and abs(df) < 1e-12
        # and just inside the bound the loop is stable, just outside not
        mb = th.mu_max_closed(d)
        assert th.dominant_pole(0.999 * mb, d) < 1 < th.dominant_pole(1.001 * mb, d)


def test_table_5_1_against_the_thesis():
    """Every printed entry agrees to three decimals except mu_opt at d = 3, printed 0.101 where
    the closed form (5.45) and the roots of (5.50) both give 0.1055."""
    rows = {r["d"]: r for r in th.table([1, 3, 10, 20])}
    # the thesis prints three decimals: a correct entry is within rounding (5e-4) of the value
    for d, (mmax, mopt, popt) in th.THESIS_TABLE_5_1.items():
        r = rows[d]
        assert r["mu_max"] == pytest.approx(mmax, abs=6e-4)
        assert r["p_opt"] == pytest.approx(popt, abs=6e-4)
        if d == 3:
            assert r["mu_opt"] == pytest.approx(0.1055, abs=1e-4) and abs(r["mu_opt"] - mopt) > 4e-3
        else:
            assert r["mu_opt"] == pytest.approx(mopt, abs=6e-4)


def test_afc_table_command():
    r = CliRunner().invoke(app, ["afc-table", "--delays", "1,10", "--json"])
    assert r.exit_code == 0
    rows = json.loads(r.stdout)
    assert [x["d"] for x in rows] == [1, 10] and rows[0]["mu_max"] == pytest.approx(1.0)
    assert CliRunner().invoke(app, ["afc-table", "--delays", "a,b"]).exit_code == 2
