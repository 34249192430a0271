"""What the generated controller holds: every block of the runtime controller, read from the
artefacts through their typed classes and put in the realisation the simulator uses.

The realisation of each LTI block is the simulator's own (:meth:`ambdesign.sim.engine.Diagram.lti`
with ``realise="auto"``): above 8 states the block-diagonal Schur form of the diagonally balanced
A (1x1 and 2x2 blocks, exact zeros elsewhere), B and C transformed with it, and the arithmetic in
the generated C keeps the simulator's order of summation (row by row: C x, then D u; A x over the
nonzeros of the row in column order, then B u).  That is what makes the compiled controller
reproduce the Python one to rounding.  The same realisation is used in single precision: its
A is block diagonal in 1x1/2x2 blocks of the modal form, so each state's rounding stays local
to its mode (a companion or dense observer form would not keep the poles of lightly damped modes
in float).

Blocks (names used in the C code and by :mod:`ambdesign.deploy.binding`):

=========  ==============================================  =====================================
lqgi       LQGi with the AFC/anti-windup port, [e, r1] -> u  afc.h5 ``lqgi_r1`` (A, C = stabilise.h5 ``lqgi``)
liftoff    lift-off LQGi, e -> u                            stabilise.h5 ``liftoff``
bank       GTDF residual generators, [u - u0, y] -> r       detect.h5 ``residual_i`` stacked
est        target-fault estimators, [u - u0, y] -> f_hat    detect.h5 ``estimator_i`` stacked
dobc_r     DOBC observer residual, [u - u0, y] -> r0        invert.h5 ``dobc_Ru``, ``dobc_Ry`` (shared A)
dobc_q     DOBC estimator, r0 -> d_hat                      invert.h5 ``dobc_Q``
f_r        IAFC inversion filter F_R, r -> r1 (or r2)       afc.h5 ``F_R``
=========  ==============================================  =====================================

Besides the LTI blocks, the decision's speed-tracking notches and DC tracker
(:mod:`ambdesign.detect.notch`: the canceller of ``synchronous_notch`` on the encoder angle, run
while the measured speed is above 0) are given by ``notch_h`` (the harmonics, the DC tracker's
h = 0 first) and ``notch_mu`` (mu = pi B dt of each, :func:`ambdesign.detect.notch.notch_mu`),
read from detect.h5, which records the ``detect.decision`` settings they were designed with
(:meth:`ambdesign.artefacts.DetectArtefact.notch_settings`, version 2 on; an older detect.h5 is
refused: re-run ``amb detect``).  A recipe given beside the artefacts is only checked against
them (:func:`check_recipe`), never read in their place.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..artefacts import AFCArtefact, DetectArtefact, InvertArtefact, StabiliseArtefact
from ..errors import ArtefactError


@dataclass
class Block:
    """One LTI block in its runtime realisation x+ = A x + B u, y = C x + D u; ``T`` maps the
    runtime state to the artefact's (x_artefact = T x), None when realised as stored."""

    name: str
    A: np.ndarray
    B: np.ndarray
    C: np.ndarray
    D: np.ndarray
    T: np.ndarray | None
    source: str

    @property
    def nx(self) -> int:
        return self.A.shape[0]

    @property
    def nu(self) -> int:
        return self.B.shape[1]

    @property
    def ny(self) -> int:
        return self.C.shape[0]

    def flops(self) -> int:
        """Multiply-adds per sample (two flops each), nonzeros only."""
        return 2 * int(sum(np.count_nonzero(M) for M in (self.A, self.B, self.C, self.D)))


@dataclass
class ControllerSpec:
    dt: float
    blocks: dict[str, Block]
    u0: np.ndarray  # levitation operating point the bank and the DOBC subtract (V)
    eps: np.ndarray  # decision thresholds eps_i
    residual_sizes: list[int]
    window: int  # alpha = T(z) beta moving average length
    norm_window: int  # residual-norm window (1: instantaneous)
    handover_samples: int
    configuration: int  # 1: AFC at the integrators (r1), 2: at the plant input (r2)
    objective: str  # "u" or "y"
    mu: float
    harmonics: tuple[int, ...]
    d1: int
    d2: int
    engage_hz: float
    Ki: np.ndarray  # the LQGi's integrator gain (anti-windup)
    aw_gain: float = 0.5
    u_lim_v: float = 10.0
    have_dobc: bool = True
    dobc_speed_max_hz: float = float("inf")  # the DOBC's speed schedule (invert.h5 dobc_speed_max_hz): off above it
    dc_block_hz: float = 0.0  # the IAFC error's DC blocker (block "dcb"; 0: none), ambdesign.afc.sim.dc_block_corner_hz
    notch_h: tuple[float, ...] = ()  # the residual canceller's harmonics (0: the DC tracker), ambdesign.detect.notch
    notch_mu: tuple[float, ...] = ()  # its step mu = pi B dt per harmonic
    notch_source: str = ""  # where the notch parameters come from
    files: dict[str, Path] = field(default_factory=dict)
    headers: dict[str, dict] = field(default_factory=dict)

    @property
    def total_states(self) -> int:
        n = sum(b.nx for b in self.blocks.values())
        n += 4 * (self.norm_window - 1) + 4 * (self.window - 1)  # moving-average shift registers
        n += 8 * len(self.harmonics) + (self.d2 + 1)  # IAFC weights a, b and the angle history
        n += 2 * len(self.notch_h) * self.blocks["bank"].ny  # the residual canceller's weights a, b
        return n


def realise(name: str, A, B, C, D, source: str, auto: bool = True) -> Block:
    """The simulator's realisation of an LTI block (see the module docstring)."""
    from ..sim.engine import _block_diagonal_basis

    A, B, C, D = (np.atleast_2d(np.asarray(m, float)) for m in (A, B, C, D))
    T = None
    if auto and A.shape[0] > 8:
        bd = _block_diagonal_basis(A)
        if bd is not None:
            A, T = bd
            B, C = np.linalg.solve(T, B), C @ T
    return Block(name, A, B, C, D, T, source)


def _stack(systems: list) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Systems on the same input with stacked outputs (:func:`ambdesign.detect.bank.parallel`)."""
    import scipy.linalg as sla

    return (sla.block_diag(*[s.A for s in systems]), np.vstack([s.B for s in systems]),
            sla.block_diag(*[s.C for s in systems]), np.vstack([s.D for s in systems]))


def read_artefacts(folder: Path) -> dict:
    """stabilise, detect, invert, afc from ``folder``, each checked against the inputs it records
    (an artefact made from another stabilise.h5 than the one beside it is stale or from another
    recipe); :class:`ArtefactError` naming the file otherwise."""
    folder = Path(folder)
    order = [("stabilise", StabiliseArtefact), ("detect", DetectArtefact), ("invert", InvertArtefact),
             ("afc", AFCArtefact)]
    out = {}
    for name, cls in order:
        p = folder / cls.FILENAME
        if not p.exists():
            raise ArtefactError(f"{p}: artefact not found: amb deploy needs stabilise.h5, detect.h5, invert.h5 and "
                                f"afc.h5 in {folder} (run `amb design` first)")
        art = cls.read(p)
        for dep, sha in art.header.inputs.items():
            dp = folder / f"{dep}.h5"
            if dep in ("stabilise", "detect", "invert", "afc") and not dp.exists():
                raise ArtefactError(f"{dp}: artefact not found ({p} was made from it)")
            if dp.exists():
                from ..artefact import matches_recorded

                if not matches_recorded(dp, sha):
                    raise ArtefactError(
                        f"{p}: stale or from another recipe: it was made from a different {dp.name} than the one in "
                        f"{folder} (re-run `amb run` on one recipe so that every artefact comes from the same chain)")
        out[name] = art
    return out


def notch_params(settings, dt: float) -> tuple[tuple[float, ...], tuple[float, ...]]:
    """(harmonics h, steps mu) of the decision's canceller exactly as
    :func:`ambdesign.detect.notch.synchronous_notch` builds them from the ``detect.decision``
    keys ``notch_harmonics``, ``notch_bandwidth_hz``, ``notch_dc_bandwidth_hz`` (``settings``:
    a mapping of them, as :meth:`~ambdesign.artefacts.DetectArtefact.notch_settings` gives,
    or an object with them as attributes, as :class:`ambdesign.recipe.DecisionSpec`): the DC
    tracker (h = 0, mu_0 = pi f_c dt) first when f_c > 0, then each harmonic with mu = pi B dt."""
    from ..detect.notch import canceller_lines

    get = settings.__getitem__ if isinstance(settings, dict) else lambda k: getattr(settings, k)
    h, mu = canceller_lines(get("notch_harmonics"), get("notch_bandwidth_hz"), dt, get("notch_dc_bandwidth_hz"))
    return tuple(h), tuple(float(m) for m in mu)


def check_recipe(arts: dict, recipe, recipe_path) -> None:
    """Check that the artefacts ``arts`` (:func:`read_artefacts`) were made from ``recipe``
    (loaded from ``recipe_path``): the decision's notch settings recorded in detect.h5 equal the
    recipe's ``detect.decision`` keys, and each artefact's recipe hash is the one its stage
    computes from the recipe (:meth:`ambdesign.contracts.Stage.recipe_hash`, the pipeline's
    staleness rule).  The artefacts are what is deployed; a recipe that disagrees is a user error
    (:class:`ArtefactError`, one paragraph naming the file, the key and both values), never an
    override."""
    from ..contracts import BY_NAME

    de = arts["detect"]
    rec = de.notch_settings()
    dec = recipe.detect.decision
    for k in DetectArtefact.NOTCH_KEYS:
        if getattr(dec, k) == "auto":  # the rule's value is detect.h5's (the recipe hash below ties the two)
            continue
        want = [int(x) for x in getattr(dec, k)] if k == "notch_harmonics" else float(getattr(dec, k))
        if want != rec[k]:
            raise ArtefactError(
                f"{recipe_path}: detect.decision.{k} = {want} disagrees with {de.path}, which was designed with "
                f"{k} = {rec[k]}; amb deploy compiles the settings the bank was designed with (detect.h5's), so pass the "
                f"recipe these artefacts were made from, or none (the settings come from detect.h5), or re-run "
                f"`amb run` with this recipe first")
    for name, art in arts.items():
        if art.header.recipe_sha256 != BY_NAME[name].recipe_hash(recipe):
            raise ArtefactError(
                f"{art.path}: stale or from another recipe: made from other values of the recipe fields "
                f"{', '.join(BY_NAME[name].recipe_fields)} than {recipe_path}'s (a default that this ambdesign changed "
                f"counts too, as in `amb run`); pass the recipe these artefacts were made from, or none, or re-run "
                f"`amb run` with this recipe first")


def build_spec(folder: Path, harmonics: tuple[int, ...] | None = None, aw_gain: float = 0.5,
               u_lim_v: float = 10.0, recipe=None, recipe_path=None) -> ControllerSpec:
    """The controller of the artefacts in ``folder``.  The residual canceller's notches and DC
    tracker are the ones detect.h5 records (:meth:`DetectArtefact.notch_settings`; a detect.h5
    without them raises :class:`ArtefactError`: re-run ``amb detect``).  ``recipe`` (a loaded
    :class:`ambdesign.recipe.Recipe`, from ``recipe_path``): when given, the artefacts are checked
    against it (:func:`check_recipe`) and a disagreement raises :class:`ArtefactError`."""
    arts = read_artefacts(folder)
    notches = arts["detect"].notch_settings()
    if recipe is not None:
        check_recipe(arts, recipe, recipe_path or recipe.name)
    st, de, iv, af = arts["stabilise"], arts["detect"], arts["invert"], arts["afc"]
    K, Kr1 = st.lqgi, af.lqgi_r1
    where = f"{af.path}"
    if Kr1.B.shape[1] != 8 or not np.array_equal(Kr1.A, K.A) or not np.array_equal(Kr1.C, K.C) \
            or not np.array_equal(Kr1.B[:, :4], K.B):
        raise ArtefactError(f"{where}: lqgi_r1 is not the LQGi of {st.path} with an r1 port (stale afc.h5?)")
    dt = float(K.dt)
    for nm, s in [("liftoff", st.liftoff), ("F_R", af.F_R)]:
        if abs(float(s.dt) - dt) > 1e-15:
            raise ArtefactError(f"{where}: {nm} has sample time {s.dt}, the LQGi {dt}")
    blocks: dict[str, Block] = {}
    blocks["lqgi"] = realise("lqgi", Kr1.A, Kr1.B, Kr1.C, Kr1.D, f"{af.path}: lqgi_r1")
    L = st.liftoff
    blocks["liftoff"] = realise("liftoff", L.A, L.B, L.C, L.D, f"{st.path}: liftoff")
    m = 4
    res = [de.residual[i] for i in sorted(de.residual)]
    est = [de.estimator[i] for i in sorted(de.estimator)]
    if len(res) != m or len(est) != m:
        raise ArtefactError(f"{de.path}: expected 4 residual generators and 4 estimators, found {len(res)}, {len(est)}")
    A, B, C, D = _stack(res)
    if np.any(D[:, :m]):
        raise ArtefactError(f"{de.path}: a residual generator has a direct feedthrough from u (algebraic loop)")
    blocks["bank"] = realise("bank", A, B, C, D, f"{de.path}: residual_1..4")
    blocks["est"] = realise("est", *_stack(est), f"{de.path}: estimator_1..4")
    have_dobc = iv.dobc_available
    if have_dobc:
        Ru, Ry, Q = iv.dobc_Ru, iv.dobc_Ry, iv.dobc_Q
        if not (np.array_equal(Ru.A, Ry.A) and np.array_equal(Ru.C, Ry.C)) or np.any(Ru.D):
            raise ArtefactError(f"{iv.path}: dobc_Ru and dobc_Ry do not share their observer (A, C)")
        blocks["dobc_r"] = realise("dobc_r", Ru.A, np.hstack([Ru.B, Ry.B]), Ru.C, np.hstack([Ru.D, Ry.D]),
                                   f"{iv.path}: dobc_Ru, dobc_Ry")
        blocks["dobc_q"] = realise("dobc_q", Q.A, Q.B, Q.C, Q.D, f"{iv.path}: dobc_Q")
    F = af.F_R
    blocks["f_r"] = realise("f_r", F.A, F.B, F.C, F.D, f"{af.path}: F_R")
    mt = af.metrics
    from ..afc.sim import dc_block
    from ..verify.afc_scenarios import design_dc_block_hz

    f_dcb = design_dc_block_hz(mt)  # the corner the afc stage recorded, as verify reads it
    if f_dcb > 0:
        H = dc_block(f_dcb, dt)
        blocks["dcb"] = realise("dcb", H.A, H.B, H.C, H.D, f"{af.path}: speed_min_hz (DC blocker rule)", auto=False)
    harm = tuple(harmonics) if harmonics else (1,)
    mu = float(mt["mu"]) if len(harm) == 1 else float(mt["mu_double"])
    Ki = np.asarray(st.lqgi_gains["Ki"], float)
    sizes = [int(s) for s in np.atleast_1d(de.residual_sizes)]
    nw = int(np.asarray(de.norm_window_samples).item()) if de.norm_window_samples is not None else 1
    nh, nmu = notch_params(notches, dt)
    src = (f"{Path(de.path).name}: detect.decision as designed: notch_harmonics {notches['notch_harmonics']}, notch_bandwidth_hz "
           f"{notches['notch_bandwidth_hz']:g}, notch_dc_bandwidth_hz {notches['notch_dc_bandwidth_hz']:g}")
    spec = ControllerSpec(
        dt=dt, blocks=blocks, u0=np.asarray(de.u0, float).ravel(), eps=np.asarray(de.threshold, float).ravel(),
        residual_sizes=sizes, window=int(np.asarray(de.window_samples).item()), norm_window=nw,
        handover_samples=max(1, int(round(float(st.metrics["handover_s"]) / dt))),
        configuration=int(af.configuration or 1), objective=str(af.objective or "u"), mu=mu, harmonics=harm,
        d1=int(mt["d1"]), d2=int(mt["d2"]), engage_hz=float(mt.get("engage_speed_hz", 0.0)), Ki=Ki,
        aw_gain=aw_gain, u_lim_v=u_lim_v, have_dobc=have_dobc,
        dobc_speed_max_hz=float(iv.metrics.get("dobc_speed_max_hz", float("inf"))), dc_block_hz=f_dcb, notch_h=nh, notch_mu=nmu,
        notch_source=src,
        files={k: Path(a.path) for k, a in arts.items()},
        headers={k: {"recipe_sha256": a.header.recipe_sha256, "created_utc": a.header.created_utc}
                 for k, a in arts.items()})
    if spec.window < 1 or spec.norm_window < 1:
        raise ArtefactError(f"{de.path}: window_samples and norm_window_samples must be at least 1")
    if sum(sizes) != blocks["bank"].ny:
        raise ArtefactError(f"{de.path}: residual_sizes {sizes} do not add up to the {blocks['bank'].ny} residuals")
    return spec
