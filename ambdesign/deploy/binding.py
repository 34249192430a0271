"""The generated library compiled with the system C compiler and loaded with ctypes (tests and
benchmarks; the firmware build uses the generated Makefile)."""

from __future__ import annotations

import ctypes as C
import shutil
import subprocess
import tempfile
from pathlib import Path

import numpy as np

from ..errors import AmbError
from .codegen import BLOCK_IDS, MODE_BITS

CFLAGS = ["-std=c99", "-O2", "-Wall", "-Wextra", "-Werror"]


def mode(*names: str) -> int:
    """The mode word of the named blocks: mode("LQGI", "BANK")."""
    m = 0
    for n in names:
        m |= 1 << MODE_BITS[n.upper()][0]
    return m


class Status(C.Structure):
    _fields_ = [("beta", C.c_double * 4), ("alpha", C.c_double * 4), ("d_hat", C.c_double * 4),
                ("f_hat", C.c_double * 4), ("handover", C.c_double), ("u_unsat", C.c_double * 4),
                ("mode", C.c_uint32), ("saturated", C.c_uint32), ("iafc_engaged", C.c_int32), ("steps", C.c_uint32)]


def compile_library(src_dir: Path, build_dir: Path | None = None, extra_flags: list[str] | None = None) -> Path:
    """cc -shared of amb_controller.c (with the warnings of the generated Makefile as errors)."""
    cc = shutil.which("cc") or shutil.which("gcc")
    if cc is None:
        raise AmbError("no C compiler (cc) on PATH: the deploy tests and benchmarks need one")
    build_dir = Path(build_dir or tempfile.mkdtemp(prefix="amb_deploy_"))
    build_dir.mkdir(parents=True, exist_ok=True)
    so = build_dir / "libamb_controller.so"
    cmd = [cc, *CFLAGS, *(extra_flags or []), "-fPIC", "-shared", str(Path(src_dir) / "amb_controller.c"),
           "-I", str(src_dir), "-lm", "-o", str(so)]
    p = subprocess.run(cmd, capture_output=True, text=True)
    if p.returncode:
        raise AmbError(f"{src_dir}/amb_controller.c does not compile: {' '.join(cmd)}\n{p.stderr}")
    return so


class Controller:
    """One amb_state of the compiled library."""

    def __init__(self, so: Path, spec, mode_word: int):
        self.lib = C.CDLL(str(so))
        self.spec = spec
        L = self.lib
        dp = C.POINTER(C.c_double)
        L.amb_sizeof_state.restype = C.c_uint32
        L.amb_init.argtypes = [C.c_void_p, C.c_uint32]
        L.amb_set_mode.argtypes = [C.c_void_p, C.c_uint32]
        L.amb_step.argtypes = [C.c_void_p, dp, C.c_double, C.c_double, dp, C.POINTER(Status)]
        L.amb_residual_notch.argtypes = [C.c_void_p, C.c_void_p, C.c_double, C.c_double]
        L.amb_start_handover.argtypes = [C.c_void_p]
        L.amb_set_reference.argtypes = [C.c_void_p, dp]
        L.amb_block_state.argtypes = [C.c_void_p, C.c_int32, C.POINTER(C.c_int32)]
        L.amb_block_state.restype = C.c_void_p
        L.amb_info.restype = C.c_char_p
        self.state = C.create_string_buffer(int(L.amb_sizeof_state()) + 64)
        self.ptr = C.cast(self.state, C.c_void_p)
        L.amb_init(self.ptr, mode_word)
        self.y = (C.c_double * 4)()
        self.u = (C.c_double * 4)()
        self.st = Status()
        self.single = b'"precision": "single"' in L.amb_info()
        self._step = L.amb_step
        self._yp = C.cast(self.y, dp)
        self._up = C.cast(self.u, dp)
        self._sp = C.byref(self.st)

    def set_mode(self, m: int):
        self.lib.amb_set_mode(self.ptr, m)

    def set_reference(self, r):
        arr = (C.c_double * 4)(*[float(v) for v in r])
        self.lib.amb_set_reference(self.ptr, C.cast(arr, C.POINTER(C.c_double)))

    def start_handover(self):
        self.lib.amb_start_handover(self.ptr)

    def block_state(self, name: str) -> np.ndarray:
        """A view of a block's runtime state (writable)."""
        n = C.c_int32()
        p = self.lib.amb_block_state(self.ptr, BLOCK_IDS.index(name), C.byref(n))
        ct_ = C.c_float if self.single else C.c_double
        return np.ctypeslib.as_array(C.cast(p, C.POINTER(ct_)), shape=(max(n.value, 1),))[: n.value]

    def set_block_state(self, name: str, x_artefact: np.ndarray):
        """The state in the artefact's coordinates, transformed as the simulator does (solve(T, x))."""
        b = self.spec.blocks[name]
        x = np.asarray(x_artefact, float)
        if b.T is not None:
            x = np.linalg.solve(b.T, x)
        self.block_state(name)[:] = x

    def step(self, y, angle: float, speed: float) -> np.ndarray:
        self.y[0], self.y[1], self.y[2], self.y[3] = y[0], y[1], y[2], y[3]
        self._step(self.ptr, self._yp, angle, speed, self._up, self._sp)
        return np.array(self.u[:])

    def residual_notch(self, r, angle: float, speed: float) -> np.ndarray:
        """``amb_residual_notch`` alone on one sample of residuals ``r`` (the bank's
        ``AMB_NR`` components, in the build's precision): the canceller's error."""
        buf = np.ascontiguousarray(r, np.float32 if self.single else np.float64).copy()
        self.lib.amb_residual_notch(self.ptr, buf.ctypes.data, float(angle), float(speed))
        return buf.astype(float)

    def status(self) -> dict:
        s = self.st
        return {"beta": np.array(s.beta[:]), "alpha": np.array(s.alpha[:]), "d_hat": np.array(s.d_hat[:]),
                "f_hat": np.array(s.f_hat[:]), "handover": s.handover, "saturated": s.saturated,
                "mode": s.mode, "iafc_engaged": s.iafc_engaged}
