"""Bad command lines and output paths: refused before any work (``--out`` a file, below a file,
not writable; ``amb export -o`` into a missing folder, below a file, with the wrong suffix),
argument errors, sizes that would run for minutes.  Exit 2, no traceback."""

import os
import time

import pytest

from bad_inputs import amb, recipe_file
from conftest import SMALL


@pytest.fixture
def rp(tmp_path):
    return recipe_file(tmp_path, SMALL)


def _file(tmp_path):
    f = tmp_path / "afile"
    f.write_text("x")
    return f


OUT = {
    "out_is_a_file": (lambda t: _file(t), "is a file"),
    "out_below_a_file": (lambda t: _file(t) / "sub", "is a file"),
    "out_two_below_a_file": (lambda t: _file(t) / "a" / "b", "is a file"),
    "out_cannot_be_created": (lambda t: "/sys/amb-cannot-exist", "cannot"),
    "out_read_only_folder": (lambda t: "/sys/kernel", "cannot write"),
    "out_read_only_tree": (lambda t: "/proc/self/amb-out", "cannot"),
}


@pytest.mark.parametrize("case", sorted(OUT))
@pytest.mark.parametrize("command", ["plant", "run"])
def test_out_probed_before_computing(tmp_path, rp, case, command):
    target, says = OUT[case]
    t0 = time.process_time()
    amb(command, rp, "--out", target(tmp_path), code=2, says=("--out", says))
    assert time.process_time() - t0 < 2.0  # refused before the plant was built


@pytest.mark.skipif(os.geteuid() == 0, reason="root writes into read-only folders")
def test_out_without_write_permission(tmp_path, rp):
    d = tmp_path / "ro"
    d.mkdir()
    d.chmod(0o500)
    try:
        amb("plant", rp, "--out", d, code=2, says="cannot write")
    finally:
        d.chmod(0o700)


@pytest.fixture
def artefact(stage_chain):
    return stage_chain("plant")[1] / "plant.h5"


EXPORT = {
    "format_xls": (["--format", "xls"], "expected one of mat, npz, json"),
    "json_into_mat": (["--format", "json", "-o", "{t}/x.mat"], "--format is json"),
    "npz_no_suffix": (["--format", "npz", "-o", "{t}/x"], "no suffix"),
    "missing_folder": (["--format", "mat", "-o", "{t}/missing/x.mat"], "does not exist"),
    "below_a_file": (["--format", "mat", "-o", "{t}/afile/x.mat"], "is a file"),
    "no_format": ([], "--format"),
}


@pytest.mark.parametrize("case", sorted(EXPORT))
def test_bad_export(tmp_path, artefact, case):
    _file(tmp_path)
    args, says = EXPORT[case]
    amb("export", artefact, *[a.format(t=tmp_path) for a in args], code=2, says=says)
    assert not any(p.suffix in (".mat", ".npz", ".json") for p in tmp_path.rglob("*"))


def test_export_into_a_folder(tmp_path, artefact):
    amb("export", artefact, "--format", "json", "-o", tmp_path, code=0)
    assert (tmp_path / "plant.json").is_file()
    assert (tmp_path / "plant.json").stat().st_mode & 0o777 == 0o666 & ~_umask()


def _umask():
    m = os.umask(0)
    os.umask(m)
    return m


def test_export_of_missing_and_corrupt_files(tmp_path):
    amb("export", tmp_path / "none.h5", "--format", "mat", code=2, says="not found")
    (tmp_path / "bad.h5").write_bytes(b"junk")
    amb("export", tmp_path / "bad.h5", "--format", "mat", code=2, says="not a readable HDF5")


RECORDS = {
    "records_format_xml": (["--format", "xml", "--out", "{t}/r"], "csv or h5"),
    "records_out_a_file": (["--out", "{t}/afile"], "is a file"),
    "records_out_below_file": (["--out", "{t}/afile/r"], "is a file"),
}


@pytest.mark.parametrize("case", sorted(RECORDS))
def test_bad_export_records(tmp_path, artefact, case):
    _file(tmp_path)
    args, says = RECORDS[case]
    amb("export-records", artefact, *[a.format(t=tmp_path) for a in args], code=2, says=says)


def test_export_records_of_a_non_plant(tmp_path, stage_chain):
    amb("export-records", stage_chain("identify")[1] / "identify.h5", "--out", tmp_path / "r", code=2,
        says="expected 'ambdesign.plant'")


AFC_TABLE = {
    "delays_100000": (["--delays", "100000"], "at most"),
    "delays_61": (["--delays", "1,61"], "at most"),
    "many_delays": (["--delays", ",".join(str(i) for i in range(1, 30))], "at most 20"),
    "delays_text": (["--delays", "one,two"], "positive integers"),
    "delays_zero": (["--delays", "0"], "positive integers"),
    "delays_negative": (["--delays", "-3"], "positive integers"),
    "delays_empty": (["--delays", ""], "positive integers"),
    "delays_float": (["--delays", "2.5"], "positive integers"),
    "tones_zero": (["--tones", "0"], "tones"),
    "tones_100": (["--tones", "100"], "tones"),
    "tones_text": (["--tones", "many"], "tones"),
}


@pytest.mark.parametrize("case", sorted(AFC_TABLE))
def test_bad_afc_table(case):
    args, says = AFC_TABLE[case]
    amb("afc-table", *args, code=2, says=says)


ARGS = {
    "unknown_command": (["desing"], "No such command"),
    "check_without_recipe": (["check"], "give a RECIPE"),
    "plant_without_recipe": (["plant"], "Missing argument"),
    "unknown_option": (["plant", "r.yaml", "--bogus"], "No such option"),
    "show_without_file": (["show"], "Missing argument"),
    "explain_unknown_key": (["check", "--explain", "stabilise.gate"], "unknown recipe key"),
    "explain_empty_key": (["check", "--explain", ""], "unknown recipe key"),
    "out_without_value": (["plant", "r.yaml", "--out"], "requires an argument"),
}


@pytest.mark.parametrize("case", sorted(ARGS))
def test_bad_arguments(case):
    args, says = ARGS[case]
    amb(*args, code=2, says=says)


def test_stage_with_missing_recipe(tmp_path):
    amb("plant", tmp_path / "none.yaml", "--out", tmp_path / "o", code=2, says="recipe file not found")
