"""The modal table's disk cache (truth.modal_table, issue 19): a stored table is bit for bit the
computed one, the key follows the spindle, and an unreadable file is rebuilt."""

import numpy as np

from ambdesign.bench import truth
from ambdesign.bench.spindle import build_spindle
from ambdesign.recipe import BenchPlant

H = 1e-4 / 4


def test_disk_table_is_the_computed_one(tmp_path, monkeypatch):
    monkeypatch.setenv("AMB_CACHE_DIR", str(tmp_path))
    sp = build_spindle(BenchPlant())
    ref = truth._build_modal_table(sp, H, 2.0, 6, 3.0)  # 0..10 Hz, computed, no cache involved
    a = truth.modal_table(sp, H, 10.0)  # miss: computed and stored
    files = list((tmp_path / "modal_tables").glob("modal_table_*.npz"))
    assert len(files) == 1
    b = truth.modal_table(build_spindle(BenchPlant()), H, 10.0)  # a fresh spindle: read from disk
    assert a.tobytes() == ref.tobytes() and b.tobytes() == ref.tobytes()
    # another sub-interval, or a spindle with other damping, is another key, not the stored table
    truth.modal_table(build_spindle(BenchPlant()), H / 2, 10.0)
    assert len(list((tmp_path / "modal_tables").glob("modal_table_*.npz"))) == 2
    sp3 = build_spindle(BenchPlant())
    sp3.__dict__["zeta"] = np.asarray(sp3.zeta) * 1.5
    d = truth.modal_table(sp3, H, 10.0)
    assert not np.array_equal(d, ref)
    assert len(list((tmp_path / "modal_tables").glob("modal_table_*.npz"))) == 3
    # a torn file is rebuilt, bit for bit
    files[0].write_bytes(b"not a table")
    c = truth.modal_table(build_spindle(BenchPlant()), H, 10.0)
    assert c.tobytes() == ref.tobytes()


def test_state_readable_after_disk_table(tmp_path, monkeypatch):
    """A run's state left in block coordinates of a disk-loaded table converts back as with a
    computed one (physical_state builds the basis on demand)."""
    monkeypatch.setenv("AMB_CACHE_DIR", str(tmp_path))
    sp = build_spindle(BenchPlant())
    truth.modal_table(sp, H, 10.0)
    sp2 = build_spindle(BenchPlant())
    truth.modal_table(sp2, H, 10.0)  # from disk: no bases on this spindle
    assert not sp2.__dict__.get("_modal_bases")
    x = np.zeros(truth.n_state(sp))
    rng = np.random.default_rng(0)
    x[: 2 * sp.nm] = rng.standard_normal(2 * sp.nm)
    tf = truth.modal_basis(sp, 6.0)[0]
    z = x.copy()
    z[: 2 * sp.nm] = np.linalg.solve(tf, x[: 2 * sp.nm])
    z[5 * sp.nm + 13] = 4.0  # grid speed 3 (6 Hz)
    assert np.array_equal(truth.physical_state(sp, z), truth.physical_state(sp2, z))


def test_cache_keeps_the_most_recently_used_tables(tmp_path, monkeypatch):
    """A new table prunes the folder to TABLES_KEPT files, the least recently used going first (a read
    counts as a use)."""
    import os

    monkeypatch.setenv("AMB_CACHE_DIR", str(tmp_path))
    monkeypatch.setattr(truth, "TABLES_KEPT", 2)
    sp = build_spindle(BenchPlant())
    folder = tmp_path / "modal_tables"
    truth.modal_table(sp, H, 4.0)
    first = next(folder.glob("modal_table_*.npz"))
    os.utime(first, (1e9, 1e9))  # old
    truth.modal_table(build_spindle(BenchPlant()), H / 2, 4.0)
    second = [p for p in folder.glob("modal_table_*.npz") if p != first][0]
    os.utime(second, (1.5e9, 1.5e9))  # newer than first, older than now
    truth.modal_table(build_spindle(BenchPlant()), H, 4.0)  # a read of the first: now the most recent
    truth.modal_table(build_spindle(BenchPlant()), H / 3, 4.0)  # a third table: one must go
    left = set(folder.glob("modal_table_*.npz"))
    assert len(left) == 2 and first in left and second not in left
