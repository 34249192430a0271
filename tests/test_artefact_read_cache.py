"""read_artefact remembers a file's validated content while its stat identity is unchanged
(issue 19: ambdesign.artefact._parsed): a later read gets what a fresh read gets, as its own
copy; any write is seen (re-read and re-validated), and the per-call checks still run."""

import os
import time

import h5py
import numpy as np
import pytest

from ambdesign import artefact as a
from ambdesign.errors import ArtefactError


def _write(p, m=1.0):
    a.write_artefact(p, "ambdesign.afc", recipe_sha256="0" * 64, inputs={}, metrics={"m": m},
                     data={"v": np.arange(5.0)},
                     systems={"S": a.System(np.eye(2), np.ones((2, 1)), np.ones((1, 2)), np.zeros((1, 1)), 1e-4,
                                        ["u"], ["y"], ["V"], ["um"])})


def _counting(monkeypatch):
    calls = []
    orig = a._parse_artefact
    monkeypatch.setattr(a, "_parse_artefact", lambda *args: (calls.append(args[0]), orig(*args))[1])
    return calls


def _same(x: a.Artefact, y: a.Artefact):
    assert x.schema == y.schema and x.attrs == y.attrs and x.metrics == y.metrics and x.digest == y.digest
    assert x.data.keys() == y.data.keys() and all(np.array_equal(x.data[k], y.data[k]) for k in x.data)
    assert x.systems.keys() == y.systems.keys()
    assert all(np.array_equal(getattr(x.systems[k], m), getattr(y.systems[k], m)) for k in x.systems for m in "ABCD")


def test_second_read_is_the_fresh_read_and_a_copy(tmp_path, monkeypatch):
    a._PARSED.clear()
    p = tmp_path / "afc.h5"
    _write(p)
    calls = _counting(monkeypatch)
    first = a.read_artefact(p)
    second = a.read_artefact(p)
    assert len(calls) == 1  # parsed once
    _same(first, second)
    second.data["v"][0] = 99.0  # a caller's edit stays its own
    second.metrics["m"] = -1.0
    third = a.read_artefact(p)
    assert third.data["v"][0] == 0.0 and third.metrics["m"] == 1.0 and len(calls) == 1
    a._PARSED.clear()
    _same(third, a.read_artefact(p))  # what a fresh parse gives


def test_a_rewrite_or_an_in_place_edit_is_read_again(tmp_path, monkeypatch):
    a._PARSED.clear()
    p = tmp_path / "afc.h5"
    _write(p)
    calls = _counting(monkeypatch)
    assert a.read_artefact(p).metrics["m"] == 1.0
    _write(p, 2.0)  # replaced atomically
    assert a.read_artefact(p).metrics["m"] == 2.0 and len(calls) == 2
    st = os.stat(p)
    time.sleep(0.01)
    with h5py.File(p, "r+") as f:  # damaged in place, the modification time set back
        f["v"][0] = 7.0
    os.utime(p, ns=(st.st_atime_ns, st.st_mtime_ns))
    with pytest.raises(ArtefactError, match="fails its checksum"):
        a.read_artefact(p)
    assert len(calls) == 3


def test_per_call_checks_run_on_a_remembered_read(tmp_path):
    a._PARSED.clear()
    p = tmp_path / "afc.h5"
    _write(p)
    a.read_artefact(p)
    with pytest.raises(ArtefactError, match="missing datasets"):
        a.read_artefact(p, required=["nope"])
    with pytest.raises(ArtefactError, match="schema is"):
        a.read_artefact(p, schema="ambdesign.plant")
    with a.read_session() as reads:
        a.read_artefact(p)
        assert reads[str(p.resolve())] == a.content_digest(p)  # noted on a remembered read too


def test_large_datasets_are_stored_compressed_and_read_back_exactly(tmp_path):
    """The storage filters of the large datasets (deflate behind the shuffle) keep every value and
    the digests; a small dataset is stored plain."""
    a._PARSED.clear()
    p = tmp_path / "afc.h5"
    rng = np.random.default_rng(1)
    big, small = rng.standard_normal((3000, 4)), np.arange(10.0)
    a.write_artefact(p, "ambdesign.afc", recipe_sha256="0" * 64, inputs={}, data={"big": big, "small": small})
    with h5py.File(p, "r") as f:
        assert f["big"].compression == "gzip" and f["big"].shuffle and f["small"].compression is None
    art = a.read_artefact(p)
    assert np.array_equal(art.data["big"], big) and np.array_equal(art.data["small"], small)
    with h5py.File(p, "r") as f:
        assert f["big"].attrs[a.DIGEST_ATTR] == a.value_digest(big)


def test_the_memory_held_is_bounded(tmp_path, monkeypatch):
    """The oldest remembered artefacts go first when the bytes held would pass the budget."""
    a._PARSED.clear()
    monkeypatch.setattr(a, "_PARSED_BYTES", 3 * 8 * 1000 + 1000)
    paths = []
    for i in range(4):
        p = tmp_path / f"afc{i}.h5"
        a.write_artefact(p, "ambdesign.afc", recipe_sha256="0" * 64, inputs={}, data={"v": np.full(1000, float(i))})
        a.read_artefact(p)
        paths.append(str(p.resolve()))
    held = [k[0] for k in a._PARSED]
    assert held == paths[1:]  # the first went to make room for the fourth
    assert sum(v[2] for v in a._PARSED.values()) <= a._PARSED_BYTES
