"""amb --quiet / --verbose: progress lines and library warnings."""

import warnings

from ambdesign import console


def test_warnings_summarised_once_per_line(capsys):
    old = warnings.showwarning
    try:
        console.configure(1)
        for _ in range(3):
            warnings.warn_explicit("\nThe selected order 96 is greater\nthan the order of a minimal realization",
                                   UserWarning, "slycot.py", 1)
        warnings.warn_explicit("another note\nsecond line", UserWarning, "x.py", 2)
        warnings.warn_explicit("long " * 100, UserWarning, "x.py", 3)
    finally:
        warnings.showwarning = old
        console.configure(1)
        console.VERBOSITY = 1
    err = capsys.readouterr().err.splitlines()
    # the wrapped lines joined into one sentence (the first line alone stopped at "is greater")
    assert err[:2] == ["  warning (UserWarning): The selected order 96 is greater than the order of a minimal realization",
                       "  warning (UserWarning): another note second line"]
    assert len(err) == 3 and err[2].endswith("...") and len(err[2]) == len("  warning (UserWarning): ") + console.MAX_WARNING


def test_quiet_cli_prints_no_progress(small_chain, tmp_path):
    import shutil

    from typer.testing import CliRunner

    from ambdesign.cli import app

    rp, out = small_chain
    d = tmp_path / "run"
    shutil.copytree(out, d)
    r = CliRunner().invoke(app, ["--quiet", "run", str(rp), "--out", str(d)])
    console.VERBOSITY = 1
    assert r.exit_code == 0, r.output
    assert "running ..." not in r.output and "up to date" in r.output
