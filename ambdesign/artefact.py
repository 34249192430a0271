"""Versioned HDF5 artefacts (one per stage), written atomically and validated on read.

Layout (any HDF5 or MATLAB user can read it):

    /                 attrs: schema, schema_version, created_utc, ambdesign_version,
                             recipe_sha256, inputs (JSON name -> sha256), libraries (JSON)
    /metrics/<name>   scalar, array or string datasets
    /systems/<name>   group with datasets A B C D and attrs dt, input_names, output_names,
                      input_units, output_units
    /<path>           any other dataset (``data`` mapping, '/'-separated paths)

Integrity and content keys (root attrs ``content_sha256``, ``files_read``; dataset attr
``sha256``): every dataset carries the sha256 of its value (dtype, shape, bytes) and a read
refuses a dataset whose value no longer matches it (a flipped byte), and an artefact whose content
digest no longer matches its recorded ``content_sha256`` (an edited attribute).  The *content digest* of an
artefact (:func:`content_digest`) hashes the dataset digests, the group and root attributes
except the volatile ones (``created_utc``, versions, ``input_paths``) and leaves out wall-clock
timings (metrics named ``*_seconds``): a byte-identical re-run has the same content digest, so
the stages after it stay up to date.  A stage records for each input the digest of what it
*read* (the content digest of an artefact, the sha256 of a user's file's bytes), not of what
is on disk when it writes.

Writes are atomic and survive kills: a temporary ``.NAME.PID.RANDOM.tmp`` in the same folder,
fsync'ed with its folder before ``os.replace``, mode from the user's umask; SIGTERM removes
the temporaries of the process (:mod:`ambdesign.runtime`) and the temporaries of dead
processes are removed when a later write to that folder starts.
"""

from __future__ import annotations

import contextlib
import hashlib
import json
import os
import re
import secrets
import time
from dataclasses import dataclass, field
from datetime import datetime, timezone
from pathlib import Path

import control as ct
import h5py
import numpy as np

from . import __version__
from .errors import ArtefactError, NonFiniteError

@dataclass
class System:
    """A discrete (or continuous, dt = 0) state-space system with channel names and units."""

    A: np.ndarray
    B: np.ndarray
    C: np.ndarray
    D: np.ndarray
    dt: float
    input_names: list[str]
    output_names: list[str]
    input_units: list[str]
    output_units: list[str]

    def to_control(self) -> ct.StateSpace:
        return ct.ss(self.A, self.B, self.C, self.D, self.dt if self.dt else 0,
                     inputs=self.input_names, outputs=self.output_names)

    @classmethod
    def from_matrices(cls, A, B, C, D, dt, input_names, output_names, input_units=None, output_units=None):
        A, B, C, D = (np.atleast_2d(np.asarray(m, float)) for m in (A, B, C, D))
        return cls(A, B, C, D, float(dt), list(input_names), list(output_names),
                   list(input_units or [""] * len(input_names)), list(output_units or [""] * len(output_names)))


@dataclass
class Artefact:
    schema: str
    attrs: dict
    metrics: dict = field(default_factory=dict)
    systems: dict[str, System] = field(default_factory=dict)
    data: dict[str, np.ndarray] = field(default_factory=dict)
    path: Path | None = None
    digest: str = ""  # the content digest of what was read
    nan_allowed: set[str] = field(default_factory=set)  # datasets marked "not applicable" NaN (write them back so)

    @property
    def inputs(self) -> dict[str, str]:
        return json.loads(self.attrs.get("inputs", "{}"))


def sha256_file(path: str | Path) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for chunk in iter(lambda: f.read(1 << 20), b""):
            h.update(chunk)
    return h.hexdigest()


# ---------------------------------------------------------------- what a stage read ----------
# The digest of every file read in this process (resolved path -> sha256 of the bytes, or the
# content digest of an artefact), noted by the readers when they read it; write_artefact records
# these for its inputs.  ``expected`` holds the digests a stage's key was computed from: a file
# read with another digest changed while the stage ran, and the write is refused.
_READS: dict[str, str] = {}
_EXPECTED: dict[str, str] = {}
_SESSIONS = [0]  # open read sessions; outside one, an input's digest is taken when it is written


def _key(path) -> str:
    return str(Path(path).resolve())


def note_read(path: str | Path, digest: str) -> None:
    """Record that ``path`` was read with ``digest`` (the readers call this)."""
    _READS[_key(path)] = digest
    want = _EXPECTED.get(_key(path))
    if want is not None and want != digest:
        raise ArtefactError(
            f"{path}: changed while the stage ran (its content differs from the one the stage's key was made of); "
            "nothing was written, run the stage again")


def read_bytes(path: str | Path) -> bytes:
    """The bytes of a user's input file, its sha256 noted as read (hash what is read, once)."""
    data = Path(path).read_bytes()
    note_read(path, hashlib.sha256(data).hexdigest())
    return data


@contextlib.contextmanager
def read_session(expected: dict[str, str] | None = None):
    """One stage's reads: the log starts empty; ``expected`` maps a file to the digest its key used."""
    old_r, old_e = dict(_READS), dict(_EXPECTED)
    _READS.clear()
    _EXPECTED.clear()
    _EXPECTED.update({_key(k): v for k, v in (expected or {}).items()})
    _SESSIONS[0] += 1
    try:
        yield _READS
    finally:
        _SESSIONS[0] -= 1
        _READS.clear()
        _READS.update(old_r)
        _EXPECTED.clear()
        _EXPECTED.update(old_e)


def files_read() -> dict[str, str]:
    return dict(_READS) if _SESSIONS[0] else {}


# ---------------------------------------------------------------- digests --------------------
DIGEST_ATTR = "sha256"
#: dataset attribute of the datasets whose NaN entries mean "not applicable" (declared so by
#: their artefact class, ``nan_allowed``); NaN anywhere else, and Inf anywhere, is refused
NAN_ATTR = "nan_means"
#: root attributes that are not content: a re-run with the same results has the same content digest
VOLATILE_ATTRS = frozenset({"created_utc", "ambdesign_version", "libraries", "input_paths", "content_sha256",
                            "files_read"})


def _is_timing(name: str) -> bool:
    """Wall-clock timings (metrics ``*_seconds``) differ between identical runs: not content."""
    return name.startswith("metrics/") and name.endswith("_seconds")


def value_digest(v) -> str:
    """sha256 of a dataset value: kind, shape and bytes (strings element by element, UTF-8)."""
    a = np.asarray(v)
    h = hashlib.sha256()
    if a.dtype.kind in "OUS":
        h.update(f"str{a.shape}".encode())
        for x in a.ravel().tolist():
            b = x.encode() if isinstance(x, str) else bytes(x)
            h.update(len(b).to_bytes(8, "little") + b)
    else:
        h.update(f"{a.dtype.kind}{a.dtype.itemsize}{a.shape}".encode())
        h.update(np.ascontiguousarray(a).astype(a.dtype.newbyteorder("<"), copy=False).tobytes())
    return h.hexdigest()


def _canon(v):
    if isinstance(v, bytes):
        return v.decode(errors="replace")
    if isinstance(v, np.ndarray):
        return [_canon(x) for x in v.tolist()]
    if isinstance(v, (list, tuple)):
        return [_canon(x) for x in v]
    if isinstance(v, np.generic):
        return _canon(v.item())
    if isinstance(v, float) and not np.isfinite(v):
        return repr(v)
    return v


def _attrs_blob(attrs, skip=()) -> str:
    return json.dumps({k: _canon(attrs[k]) for k in sorted(attrs) if k not in skip and k != DIGEST_ATTR},
                      sort_keys=True, default=str)


def _tree_digest(f, known: dict[str, str] | None = None) -> str:
    """The content digest of an open artefact: root attributes (not the volatile ones), each
    group's attributes, each dataset's digest (``known``, else its stored ``sha256``, else its
    value) and attributes; timings left out."""
    h = hashlib.sha256()
    h.update(_attrs_blob(f.attrs, VOLATILE_ATTRS).encode())
    items = []
    f.visititems(lambda name, obj: items.append((name, obj)))
    for name, obj in sorted(items, key=lambda t: t[0]):
        if _is_timing(name):
            continue
        if isinstance(obj, h5py.Dataset):
            d = (known or {}).get(name)
            if d is None:
                d = obj.attrs.get(DIGEST_ATTR)
                d = d.decode() if isinstance(d, bytes) else d
            if d is None:
                d = value_digest(obj[()])
            h.update(f"D {name} {d} {_attrs_blob(obj.attrs)}\n".encode())
        else:
            h.update(f"G {name} {_attrs_blob(obj.attrs)}\n".encode())
    return h.hexdigest()


#: digests of files unchanged since they were digested in this process, by (kind, resolved path)
#: -> (the file's stat identity, digest); see :func:`_stat_key`
_DIGEST_CACHE: dict[tuple[str, str], tuple[tuple, str]] = {}


def _stat_key(path: str | Path) -> tuple[str, tuple]:
    """The resolved path and the stat identity of the file: device, inode, size and the
    modification and status-change times in ns.  Any write (in place or by replacing the file,
    as :func:`atomic_path` does) changes the status-change time, which no call can set back
    (``os.utime`` sets only the access and modification times), so an unchanged key is an
    unchanged file."""
    st = os.stat(path)
    return os.path.realpath(path), (st.st_dev, st.st_ino, st.st_size, st.st_mtime_ns, st.st_ctime_ns)


def _cached(kind: str, path: str | Path, compute) -> str:
    """``compute(path)``, remembered while the file's stat identity stays the same: a report or a
    diff of one run digests the same seven artefacts dozens of times (each recorded input of each
    artefact), 1.3 CPU-s a ``load_run`` without this (issue 19)."""
    real, ident = _stat_key(path)
    hit = _DIGEST_CACHE.get((kind, real))
    if hit is not None and hit[0] == ident:
        return hit[1]
    d = compute(path)
    if _stat_key(path)[1] == ident:  # not changed while it was read
        if len(_DIGEST_CACHE) > 4096:
            _DIGEST_CACHE.clear()
        _DIGEST_CACHE[(kind, real)] = (ident, d)
    return d


def content_digest(path: str | Path) -> str:
    """An artefact's content digest (see the module docstring) without reading its datasets;
    a file that is not an ambdesign artefact gets the sha256 of its bytes.  Remembered for a
    file whose stat identity has not changed since (:func:`_cached`)."""
    return _cached("content", path, _content_digest_now)


def _content_digest_now(path: str | Path) -> str:
    try:
        with h5py.File(path, "r") as f:
            if "schema" in f.attrs:
                return _tree_digest(f)
    except (OSError, ValueError):
        pass
    return sha256_file(path)


def matches_recorded(path: str | Path, recorded: str) -> bool:
    """Whether the file at ``path`` is the input an artefact recorded as ``recorded``: its content
    digest, or (files written before content digests) the sha256 of its bytes."""
    return recorded == content_digest(path) or recorded == sha256_file(path)


def input_digest(path: str | Path) -> str:
    """The digest recorded for an input: the one noted when this process read it, else its
    content digest now."""
    return (_READS.get(_key(path)) if _SESSIONS[0] else None) or content_digest(path)


# ---------------------------------------------------------------- atomic writes --------------
_TMP_RX = re.compile(r"^\.(?P<name>.+)\.(?P<pid>\d+)\.[0-9a-f]{8}\.tmp$")
# mkstemp names of earlier versions: .plant.h5.k2j4_x9q.tmp, .plant.mat.k2j4_x9q.mat, .verify.json.k2j4_x9q
_LEGACY_TMP_RX = re.compile(r"^\.[\w-]+\.(h5|mat|npz|json|html|csv)\.[a-z0-9_]{8}(\.tmp|\.mat|\.npz|\.json)?$")
_LIVE: set[str] = set()  # this process's temporaries (removed on SIGTERM, see runtime.py)
STALE_LEGACY_S = 3600.0


def temporary_name(path: Path) -> Path:
    """``.NAME.PID.RANDOM.tmp`` beside ``path``: the PID tells a later run whether it is stale."""
    return path.with_name(f".{path.name}.{os.getpid()}.{secrets.token_hex(4)}.tmp")


def _pid_alive(pid: int) -> bool:
    if pid == os.getpid():
        return True
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True


def clean_stale_temporaries(folder: str | Path) -> list[Path]:
    """Remove the temporaries of this tool in ``folder`` left by processes that are gone
    (SIGKILL, power loss); those of live processes (a concurrent run) are kept."""
    folder = Path(folder)
    removed = []
    if not folder.is_dir():
        return removed
    for p in folder.iterdir():
        if not p.name.startswith("."):
            continue
        m = _TMP_RX.match(p.name)
        if m:
            stale = not _pid_alive(int(m["pid"]))
        elif _LEGACY_TMP_RX.match(p.name) and p.is_file():  # mkstemp names of older versions
            stale = time.time() - p.stat().st_mtime > STALE_LEGACY_S
        else:
            continue
        if stale:
            try:
                if p.is_dir():
                    import shutil

                    shutil.rmtree(p)
                else:
                    p.unlink()
                removed.append(p)
            except OSError:
                pass
    return removed


def remove_live_temporaries() -> None:
    """Remove every temporary this process has open (the SIGTERM handler calls it)."""
    import shutil

    for t in list(_LIVE):
        try:
            if os.path.isdir(t):
                shutil.rmtree(t, ignore_errors=True)
            else:
                os.unlink(t)
        except OSError:
            pass
        _LIVE.discard(t)


def _umask() -> int:
    m = os.umask(0o022)
    os.umask(m)
    return m


def file_mode() -> int:
    """What ``open()`` would give a new file: 0o666 less the user's umask."""
    return 0o666 & ~_umask()


def fsync_dir(folder: str | Path) -> None:
    try:
        fd = os.open(folder, os.O_RDONLY)
    except OSError:
        return
    try:
        os.fsync(fd)
    except OSError:
        pass
    finally:
        os.close(fd)


def check_writable_folder(folder: str | Path, what: str = "--out") -> Path:
    """Refuse (AmbError) a folder that cannot take the outputs, before any work: a file, a path
    below a file, or a folder without write permission.  Creates a missing folder."""
    from .errors import AmbError

    folder = Path(folder)
    for parent in [folder, *folder.parents]:
        if parent.exists():
            if not parent.is_dir():
                raise AmbError(f"{what} {folder}: {parent} is a file, not a folder")
            break
    try:
        folder.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise AmbError(f"{what} {folder}: cannot create the folder: {exc.strerror or exc}") from None
    probe = folder / f".write-probe.{os.getpid()}.{secrets.token_hex(4)}.tmp"
    try:
        probe.write_bytes(b"")
        probe.unlink()
    except OSError as exc:
        raise AmbError(f"{what} {folder}: cannot write there ({exc.strerror or exc}); choose a writable folder") from None
    return folder


@contextlib.contextmanager
def atomic_output(path: str | Path):
    """Yield a temporary path beside ``path``; on success fsync it, give it the umask's mode,
    ``os.replace`` it onto ``path`` and fsync the folder; on any failure (or SIGTERM) remove it."""
    path = Path(path)
    clean_stale_temporaries(path.parent)
    tmp = temporary_name(path)
    _LIVE.add(str(tmp))
    try:
        yield tmp
        fd = os.open(tmp, os.O_RDWR)
        try:
            os.fsync(fd)
        finally:
            os.close(fd)
        os.chmod(tmp, file_mode())
        os.replace(tmp, path)
        _LIVE.discard(str(tmp))
        fsync_dir(path.parent)
    except BaseException:
        _LIVE.discard(str(tmp))
        Path(tmp).unlink(missing_ok=True)
        raise


def _library_versions() -> dict[str, str]:
    import importlib.metadata as md

    out = {}
    for lib in ["numpy", "scipy", "control", "slycot", "h5py", "numba", "cvxpy", "clarabel"]:
        try:
            out[lib] = md.version(lib)
        except md.PackageNotFoundError:
            pass
    return out


def _check_finite(where: str, arr: np.ndarray, exc=ArtefactError, allow_nan: bool = False):
    """Refuse NaN or Inf in ``arr``; with ``allow_nan`` (a dataset declared to hold "not
    applicable" entries) NaN is accepted and Inf still refused."""
    if np.issubdtype(arr.dtype, np.number) and not np.all(np.isfinite(arr)):
        if allow_nan and not np.any(np.isinf(arr)):
            return
        raise exc(f"{where}: contains {'Inf' if allow_nan else 'NaN or Inf'}")


def _dataset(g, name: str, arr, **kw):
    ds = g.create_dataset(name, data=arr, **kw)
    ds.attrs[DIGEST_ATTR] = value_digest(arr)
    return ds


#: How the datasets above 4096 entries are stored: deflate at level 1 behind the byte shuffle (issue
#: 19).  Measured on the default recipe's artefacts (CPU-s to write, MB on disk): plant.h5 0.36 s,
#: 10.5 MB at the former level 4 without the shuffle against 0.25 s, 9.6 MB; verify.h5 0.77 s,
#: 17.3 MB against 0.58 s, 15.8 MB (uncompressed: 0.04 s, 15.6 MB and 0.19 s, 23.5 MB).  The
#: values, their digests and the content digest do not depend on it (filters are not content).
_COMPRESSED = {"compression": "gzip", "compression_opts": 1, "shuffle": True}


def write_artefact(
    path: str | Path,
    schema: str,
    *,
    schema_version: int | None = None,
    recipe_sha256: str,
    inputs: dict[str, str | Path] | None = None,
    metrics: dict | None = None,
    systems: dict[str, System] | None = None,
    data: dict[str, np.ndarray] | None = None,
    attrs: dict | None = None,
    nan_allowed: frozenset[str] | set[str] = frozenset(),
) -> Path:
    """Write an artefact atomically (:func:`atomic_output`).  The datasets of ``data`` named in
    ``nan_allowed`` may hold NaN ("not applicable" entries; marked with the ``nan_means``
    attribute, which the reader requires for NaN); every other number must be finite.  ``inputs`` maps a name to the
    input file whose digest is recorded: the digest noted when it was read in this process
    (:func:`note_read`), else its content digest now.  Each dataset gets its ``sha256``, the
    root its ``content_sha256`` and ``files_read`` (every file read for it, with its digest)."""
    path = Path(path)
    if schema_version is None:
        from .artefacts import SCHEMAS

        if schema not in SCHEMAS:
            raise ValueError(f"unknown schema {schema}")
        schema_version = SCHEMAS[schema]
    path.parent.mkdir(parents=True, exist_ok=True)
    in_hashes = {k: input_digest(v) for k, v in (inputs or {}).items()}
    with atomic_output(path) as tmp:
        with h5py.File(tmp, "w") as f:
            f.attrs["schema"] = schema
            f.attrs["schema_version"] = int(schema_version)
            f.attrs["created_utc"] = datetime.now(timezone.utc).isoformat(timespec="seconds")
            f.attrs["ambdesign_version"] = __version__
            f.attrs["recipe_sha256"] = recipe_sha256
            f.attrs["inputs"] = json.dumps(in_hashes, sort_keys=True)
            f.attrs["input_paths"] = json.dumps({k: str(Path(v).name) for k, v in (inputs or {}).items()}, sort_keys=True)
            f.attrs["libraries"] = json.dumps(_library_versions(), sort_keys=True)
            f.attrs["files_read"] = json.dumps(files_read(), sort_keys=True)
            for k, v in (attrs or {}).items():
                f.attrs[k] = v
            g = f.create_group("metrics")
            for k, v in (metrics or {}).items():
                if isinstance(v, str):
                    _dataset(g, k, v)
                else:
                    arr = np.asarray(v)
                    arr = arr.astype(np.int64) if arr.dtype.kind in "iub" else arr.astype(float)
                    _check_finite(f"{path}: not written: metric {k}", arr, NonFiniteError)
                    _dataset(g, k, arr)
            sg = f.create_group("systems")
            for k, s in (systems or {}).items():
                h = sg.create_group(k)
                for m in "ABCD":
                    arr = np.asarray(getattr(s, m), float)
                    _check_finite(f"{path}: not written: system {k}.{m}", arr, NonFiniteError)
                    _dataset(h, m, arr)
                h.attrs["dt"] = float(s.dt)
                h.attrs["input_names"] = list(s.input_names)
                h.attrs["output_names"] = list(s.output_names)
                h.attrs["input_units"] = list(s.input_units)
                h.attrs["output_units"] = list(s.output_units)
            for k, v in (data or {}).items():
                arr = np.asarray(v)
                _check_finite(f"{path}: not written: dataset {k}", arr, NonFiniteError, allow_nan=k in nan_allowed)
                ds = _dataset(f, k, arr, **(_COMPRESSED if arr.size > 4096 else {}))
                if k in nan_allowed:
                    ds.attrs[NAN_ATTR] = "not applicable"
            digest = _tree_digest(f)
            f.attrs["content_sha256"] = digest
    return path


def _strs(a) -> list[str]:
    return [x.decode() if isinstance(x, bytes) else str(x) for x in np.atleast_1d(a)]


def read_artefact(
    path: str | Path,
    schema: str | None = None,
    *,
    version: int | None = None,
    required: list[str] = (),
    required_systems: list[str] = (),
    expected_inputs: dict[str, str | Path] | None = None,
    force: bool = False,
) -> Artefact:
    """Read and validate an artefact.  Refuses (ArtefactError) a missing, truncated or non-HDF5
    file, a wrong schema, a newer schema_version, missing datasets or systems, NaN/Inf, and,
    unless ``force``, recorded input hashes that no longer match ``expected_inputs``.

    The parsed and validated content of a file is remembered while its stat identity stays the
    same (:func:`_stat_key`, as the digests are: any write changes its status-change time), and a
    later read of it in this process gets a deep copy of it (issue 19: in a chain each artefact
    is read by the input check of every later stage and again by the stage, 3.5 CPU-s of the
    default chain's serial part).  The read is noted (:func:`note_read`) and the required records
    and the recorded inputs are checked on every call, as without it."""
    path = Path(path)
    if not path.is_file():
        raise ArtefactError(f"{path}: artefact not found (run the stage that writes it first)")
    art = _parsed(path, schema, version)
    note_read(path, art.digest)
    missing = [r for r in required if r not in art.data]
    if missing:
        raise ArtefactError(f"{path}: missing datasets {missing}")
    missing = [r for r in required_systems if r not in art.systems]
    if missing:
        raise ArtefactError(f"{path}: missing systems {missing}")
    if expected_inputs and not force:
        rec = art.inputs
        for name, p in expected_inputs.items():
            if name not in rec:
                raise ArtefactError(f"{path}: records no input '{name}'")
            if not Path(p).is_file():
                raise ArtefactError(f"{path}: its input '{name}' ({p}) is missing")
            if not matches_recorded(p, rec[name]):
                raise ArtefactError(
                    f"{path}: stale: input '{name}' ({p}) changed since it was written; re-run the stage or pass --force")
    return art


#: the validated content of artefacts read in this process, by (resolved path, schema, version) -> (the
#: file's stat identity, the Artefact, its bytes); see :func:`read_artefact`.  At most :data:`_PARSED_MAX`
#: entries and :data:`_PARSED_BYTES` bytes of arrays (the oldest go first; a long-lived process, a zoo
#: worker, reads many runs): the default chain's inputs hold 16 MB, 15 of them plant.h5's records.
_PARSED: dict[tuple, tuple[tuple, Artefact, int]] = {}
_PARSED_MAX = 16
_PARSED_BYTES = 64 << 20


def _nbytes(art: Artefact) -> int:
    return (sum(np.asarray(v).nbytes for v in art.data.values())
            + sum(getattr(s, m).nbytes for s in art.systems.values() for m in "ABCD"))


def _parsed(path: Path, schema: str | None, version: int | None) -> Artefact:
    """:func:`_parse_artefact` of ``path``, or a deep copy of the one remembered for the file's
    unchanged stat identity (its ``path`` the one given here)."""
    import copy

    real, ident = _stat_key(path)
    key = (real, schema, version)
    hit = _PARSED.get(key)
    if hit is not None and hit[0] == ident:
        art = copy.deepcopy(hit[1])
        art.path = path
        return art
    art = _parse_artefact(path, schema, version)
    size = _nbytes(art)
    if _stat_key(path)[1] == ident and size <= _PARSED_BYTES:  # not changed while it was read
        _PARSED.pop(key, None)
        while _PARSED and (len(_PARSED) >= _PARSED_MAX or sum(v[2] for v in _PARSED.values()) + size > _PARSED_BYTES):
            _PARSED.pop(next(iter(_PARSED)))  # the oldest
        if _PARSED_MAX > 0:
            _PARSED[key] = (ident, copy.deepcopy(art), size)
    return art


def _parse_artefact(path: Path, schema: str | None, version: int | None) -> Artefact:
    """The content of the artefact at ``path``, validated (:func:`read_artefact`'s refusals but
    those of the required records and the recorded inputs)."""
    try:
        f = h5py.File(path, "r")
    except OSError as exc:
        raise ArtefactError(f"{path}: not a readable HDF5 file (truncated or corrupt?): {exc}") from None
    try:
        with f:
            attrs = {k: (v.decode() if isinstance(v, bytes) else v) for k, v in f.attrs.items()}
            got = attrs.get("schema")
            if got is None:
                raise ArtefactError(f"{path}: no 'schema' attribute; not an ambdesign artefact")
            if schema is not None and got != schema:
                raise ArtefactError(f"{path}: schema is '{got}', expected '{schema}'")
            if version is None:
                from .artefacts import SCHEMAS  # the typed classes own the schema names and versions

                if got not in SCHEMAS:
                    raise ArtefactError(f"{path}: unknown schema '{got}'")
                version = SCHEMAS[got]
            ver = int(attrs.get("schema_version", -1))
            if ver > version:
                raise ArtefactError(
                    f"{path}: schema_version {ver} is newer than this ambdesign reads ({version}); upgrade ambdesign")
            if ver < 1:
                raise ArtefactError(f"{path}: invalid schema_version {ver}")
            for key in ["created_utc", "recipe_sha256", "inputs"]:
                if key not in attrs:
                    raise ArtefactError(f"{path}: missing root attribute '{key}'")
            art = Artefact(schema=got, attrs=attrs, path=path)
            known: dict[str, str] = {}

            def value(name, ds, label):
                """A dataset's value: finite (NaN only where marked "not applicable"), its stored
                checksum verified."""
                v = ds[()]
                if not isinstance(v, bytes):
                    _check_finite(f"{path}: {label}", np.asarray(v), allow_nan=NAN_ATTR in ds.attrs)
                    if NAN_ATTR in ds.attrs:
                        art.nan_allowed.add(name)
                d = value_digest(v)
                want = ds.attrs.get(DIGEST_ATTR)
                want = want.decode() if isinstance(want, bytes) else want
                if want is not None and want != d:
                    raise ArtefactError(
                        f"{path}: dataset '{name}' fails its checksum (the file was damaged or edited after it was "
                        f"written); re-run the stage that writes {path.name}")
                known[name] = d
                return v

            if "metrics" in f:
                for k, ds in f["metrics"].items():
                    if not isinstance(ds, h5py.Dataset):
                        raise ArtefactError(f"{path}: metrics/{k} is a group, expected a dataset")
                    v = value(f"metrics/{k}", ds, f"metric {k}")
                    if isinstance(v, bytes):
                        art.metrics[k] = v.decode()
                    else:
                        arr = np.asarray(v)
                        _check_finite(f"{path}: metric {k}", arr)
                        art.metrics[k] = arr.item() if arr.ndim == 0 else arr.tolist()
            if "systems" in f:
                for k, g in f["systems"].items():
                    if not isinstance(g, h5py.Group):
                        raise ArtefactError(f"{path}: systems/{k} is a dataset, expected a group with A, B, C, D")
                    try:
                        mats = [np.asarray(value(f"systems/{k}/{m}", g[m], f"system {k}.{m}"), float) for m in "ABCD"]
                    except KeyError as exc:
                        raise ArtefactError(f"{path}: system '{k}' lacks dataset {exc}") from None
                    for m, arr in zip("ABCD", mats):
                        _check_finite(f"{path}: system {k}.{m}", arr)
                    try:
                        dt = float(g.attrs.get("dt", 0.0))
                    except (TypeError, ValueError):
                        raise ArtefactError(f"{path}: system '{k}' has a dt that is not a number") from None
                    art.systems[k] = System(*mats, dt,
                                            _strs(g.attrs.get("input_names", [])), _strs(g.attrs.get("output_names", [])),
                                            _strs(g.attrs.get("input_units", [])), _strs(g.attrs.get("output_units", [])))

            def visit(name, obj):
                if isinstance(obj, h5py.Dataset) and not name.startswith(("metrics/", "systems/")):
                    art.data[name] = np.asarray(value(name, obj, f"dataset {name}"))

            f.visititems(visit)
            art.digest = _tree_digest(f, known)
            stored = attrs.get("content_sha256")
            if stored is not None and stored != art.digest:  # each dataset passed: an attribute or the set changed
                raise ArtefactError(
                    f"{path}: its content (an attribute, or which datasets it holds) changed after it was written "
                    f"(content digest {art.digest[:12]}, recorded {str(stored)[:12]}); re-run the stage that writes "
                    f"{path.name}")
    except ArtefactError:
        raise
    except (OSError, KeyError, ValueError, TypeError) as exc:
        raise ArtefactError(f"{path}: unreadable artefact content: {exc}") from None
    return art
