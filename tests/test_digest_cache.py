"""content_digest remembers a file's digest while its stat identity is unchanged
(ambdesign.artefact._cached): the same digest as computed afresh, and any write, even one that
restores the modification time, is seen."""

import os
import time

import numpy as np

from ambdesign import artefact as a


def _fresh(path):
    a._DIGEST_CACHE.clear()
    return a.content_digest(path)


def test_cached_digest_is_the_fresh_one_and_follows_writes(tmp_path):
    p = tmp_path / "x.h5"
    a.write_artefact(p, "ambdesign.afc", recipe_sha256="0" * 64, inputs={}, metrics={"m": 1.0},
                     data={"v": np.arange(3.0)})
    d0 = _fresh(p)
    assert a.content_digest(p) == d0 and len(a._DIGEST_CACHE) == 1  # from the cache
    a.write_artefact(p, "ambdesign.afc", recipe_sha256="0" * 64, inputs={}, metrics={"m": 2.0},
                     data={"v": np.arange(3.0)})  # replaced atomically: another inode
    assert a.content_digest(p) == _fresh(p) != d0


def test_in_place_edit_with_the_old_mtime_restored_is_seen(tmp_path):
    p = tmp_path / "user.bin"
    p.write_bytes(b"abcd")
    d0 = _fresh(p)
    st = os.stat(p)
    time.sleep(0.01)
    with open(p, "r+b") as f:  # same size, same inode
        f.write(b"X")
    os.utime(p, ns=(st.st_atime_ns, st.st_mtime_ns))  # the modification time set back
    assert a.content_digest(p) == a.sha256_file(p) != d0
