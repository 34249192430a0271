"""The lift-off controller against the rotor resting on its touchdown bearings (issue 14,
zoo-s0-005 ``liftoff_lqgi.touchdowns_after_lift``).

Before the lift the rotor rests on the touchdown (backup) bearings, gravity side.  There the plant
the controller sees is not the levitated one it was designed on: each bearing's share m_b of the
rotor sits on the touchdown bearing's contact spring k_c (damping c_c), a stable resonance at

    f_c = sqrt(k_c / m_b) / (2 pi)          (400 - 750 Hz on the bench and the zoo),

driven by the actuator's force ki_td k_a u through the amplifier.  A controller with much gain
near f_c closes a loop through that contact mode: it chatters on the touchdown bearing (the rotor
hops off and lands again at f_c, the coil current grows to its limit) until the lift-off
reference has pulled it clear.  The contact loop of bearing b, in the gravity direction y
(actuator axes v, w at 45 degrees to the sensor axes x, y, :func:`ambdesign.bench.spindle.rot45`),

    L(jw) = diag_b[ ki_td,b k_a |H_a(jw)| / (k_c - m_b w^2 + j c_c w) ] T_u K(e^{jwT}) S_y,

(T_u: the y force direction of each bearing's two actuator commands, S_y: the y error channels,
|H_a| the amplifier's first-order lag and the zero-order hold's sinc), and the rule's figure is its
largest singular value over the octave either side of the contact resonances,

    kappa = max_{f_c,min / 2 <= f <= 2 f_c,max} sigma_max(L(j 2 pi f)).

kappa < 1 is the small-gain condition on the contact mode: the loop through it cannot sustain an
oscillation there.  Outside that band the contact plant is its static compliance 1 / k_c (below;
the controller's integrator then winds up against the bearing, which is the lift itself) or the
mass line 1 / (m_b w^2) (above).

Every number is rig-visible: the recipe's data sheet (bearing capacity F_max, air gap g_0 and bias
current i_0; amplifier gain k_a and bandwidth; the touchdown clearance, contact stiffness and
damping) and the records' standstill command u_g, not the truth plant:

- force law of thesis ch. 2, f = k_m [(i_0 + i)^2 / (g_0 - q)^2 - (i_0 - i)^2 / (g_0 + q)^2], with
  the capacity F_max = k_m (2 i_0)^2 / g_0^2 (one coil at 2 i_0, at the centre); the current gain
  at the touchdown position q = -clearance / sqrt(2) along each actuator axis, at zero control
  current (its largest value there; the lift current lowers it):
  ki_td = 2 k_m i_0 [1 / (g_0 + |q|)^2 + 1 / (g_0 - |q|)^2] = (F_max / i_0) [(g_0 / (g_0 + |q|))^2 + (g_0 / (g_0 - |q|))^2] / 2;
- the bearing's share of the rotor from the hold force of the levitated rotor (at the centre the
  law is exactly linear in i: f = (F_max / i_0) k_a u): m_b = |f_y,b(u_g)| / g.

The rules (:data:`RULES`, stabilise.h5 metric ``liftoff_contact_rule``): 0 the lift-off LQGi of the
weight search lifts (kappa < 1); where it would chatter (kappa >= 1), the lift-off LQGi is searched
again with kappa < 1 as a constraint (:func:`ambdesign.stabilise.search.search_contact`) and that
design lifts when its design score is within the lift-off LQGi's gate (3); else the LQGi lifts
when its kappa is smaller (1), or the lift-off LQGi is kept with a warning (2).  The constraint's
limit is the small-gain condition itself, 1: no margin is added, because the bound is already
conservative in the two approximations that matter (the current gain taken at its largest, zero
control current; a contact that could pull as well as push).

Approximations (stated, not hidden): each bearing's share is a rigid mass on its own contact
spring (the two bearings decoupled), the sensor reads the rotor at the touchdown bearing, the
contact is linear (a real contact only pushes: the bound is for the rotor pressed onto it by the
bias flux, which it is).  The criterion is sufficient, not necessary, for no chatter: on the zoo
and the bench every controller that chattered in the truth's lift had kappa >= 1.2 and every
one with kappa < 1 lifted cleanly (the figures are in the note of session s35).
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import control as ct
import numpy as np

from ..bench.spindle import rot45
from ..lti import freqresp_modal

#: the contact band: this factor below the lowest and above the highest contact resonance
BAND_FACTOR = 2.0
#: frequency points per band (linear spacing; the contact resonances are wide, zeta ~ 0.4)
N_FREQ = 600


@dataclass(frozen=True)
class ContactModel:
    """The rig-visible contact loop data of :func:`contact_model` (per bearing: front, rear)."""

    ki_td_n_per_a: np.ndarray  # (2,) current gain at the touchdown position, zero control current (N/A)
    mass_kg: np.ndarray  # (2,) bearing share of the rotor from the hold force (kg)
    amp_k_a_per_v: float
    amp_bandwidth_hz: float
    contact_stiffness_n_per_m: float
    contact_damping_ns_per_m: float

    @property
    def resonance_hz(self) -> np.ndarray:
        """Contact resonance of each bearing, sqrt(k_c / m_b) / (2 pi) (Hz)."""
        return np.sqrt(self.contact_stiffness_n_per_m / self.mass_kg) / (2 * np.pi)

    #: stabilise.h5's liftoff_contact_model for this model
    KIND = "rigid"
    #: the loop figure (stabilise.liftoff_contact_criterion): the small gain, sigma_max
    CRITERION = "small_gain"
    #: frequency points of :func:`contact_loop_gain` over the band
    n_freq = N_FREQ

    def band_hz(self, dt: float) -> tuple[float, float]:
        """The band of :func:`contact_loop_gain`: f_c,min / 2 .. min(2 f_c,max, Nyquist) (Hz)."""
        f = self.resonance_hz
        return float(f.min() / BAND_FACTOR), float(min(BAND_FACTOR * f.max(), 0.5 / dt * (1 - 1e-9)))

    def plant(self, f: np.ndarray, dt: float) -> np.ndarray:
        """P_c,b(j 2 pi f) (F, 2) m/V of each bearing's rigid contact plant (module docstring): the
        amplifier's first-order lag and the zero-order hold's |sinc| times k_i,td k_a over the
        bearing-mass spring-damper k_c - m_b w^2 + j c_c w, at sample time ``dt`` (s)."""
        w = 2 * np.pi * f
        amp = np.abs(1.0 / (1.0 + 1j * f / self.amp_bandwidth_hz)) * np.abs(np.sinc(f * dt))
        return (self.ki_td_n_per_a[None, :] * self.amp_k_a_per_v * amp[:, None]
                / (self.contact_stiffness_n_per_m - self.mass_kg[None, :] * w[:, None] ** 2
                   + 1j * self.contact_damping_ns_per_m * w[:, None]))

    def loop_sv(self, f: np.ndarray, Kyy: np.ndarray, dt: float) -> np.ndarray:
        """sigma_max(L(j 2 pi f)) (F,) of the rigid bearing-mass loop diag_b(P_c,b) K_yy (module
        docstring) for K_yy (F, 2, 2) V/m at sample time ``dt`` (s)."""
        return np.linalg.svd(self.plant(f, dt)[:, :, None] * Kyy, compute_uv=False)[:, 0]

    def loop_figure(self, f: np.ndarray, Kyy: np.ndarray, dt: float) -> tuple[float, float]:
        """kappa = max sigma_max of :meth:`loop_sv` over ``f`` and where it peaks (Hz)."""
        sv = self.loop_sv(f, Kyy, dt)
        k = int(np.argmax(sv))
        return float(sv[k]), float(f[k])


@dataclass(frozen=True)
class MeasuredContact:
    """The contact plant the rig measures (issue 14, zoo s0-003): the y block of the contact FRD
    P_td (:func:`ambdesign.identify.contact.contact_frd` on the PRBS record with the rotor resting
    on its touchdown bearings, :func:`ambdesign.bench.experiments.contact_record`), from each
    bearing's y force command (V along the y force direction of its [v, w] commands) to the y
    sensors (um).  The contact loop on it is

        L(jw) = P_td,yy(jw) K_yy(e^{jwT}),        kappa = max over the band of sigma_max(L),

    the same small-gain figure as the rigid model's with P_td,yy in place of diag_b(P_c,b): the
    front-rear coupling and the rotor's bending in contact are in it, the sensor read where it
    is.  sigma_max, not the spectral radius rho(L) (the generalised Nyquist figure of
    det(I + L), P_td stable): sigma_max >= rho bounds the loop for any phase, so kappa < 1 holds
    through the FRD's estimation error in phase and the contact's nonlinearity (it only pushes),
    and it is the figure the rigid rule's limit 1 was set on.

    The band: f_c,min / 2 .. the FRD's last excited bin (below the Nyquist frequency), with f_c,b the
    frequency of the largest |P_td,yy,bb| (each bearing's contact resonance on the record).  Below
    it the contact is the static compliance the lift's integrator winds up against (the lift
    itself); above f_c the measured FRD, unlike the rigid mass line, holds the rotor's bending in
    contact, through which a controller can chatter at any frequency up to Nyquist (zoo s0-003:
    1212 Hz, between the first two bending modes), so the band is not cut at 2 f_c,max.  Between the FRD's bins
    (10 Hz apart) P_td,yy is interpolated linearly in its real and imaginary parts, so that the
    refined grid of :func:`contact_loop_gain` (the controller's sharp peaks) can be used.

    x, the rotor rolling on the clearance circle, is not in the rule: it is not pressed on the
    bearing (the record does not excite it), its plant is the free rotor's (no contact spring
    acts tangentially), which the controller stabilises in levitation already.
    """

    f_hz: np.ndarray  # (F,) the FRD's bins
    P_yy_um_per_v: np.ndarray  # (F, 2, 2)
    coherence: np.ndarray  # (F, 2) the multiple coherence of the y outputs [y_f, y_r]
    #: (F,) the y block's relative random error eps (:func:`measured_contact`); None: every bin measured
    error: np.ndarray | None = None
    #: (F,) um/V: the record's bound on sigma_max(P_td,yy) whatever the coherence (:func:`measured_contact`)
    gain_bound_um_per_v: np.ndarray | None = None

    KIND = "measured"
    CRITERION = "small_gain"
    n_freq = N_FREQ
    #: a bin is measured where the y block's relative random error eps is at most this (one standard
    #: deviation, 10 %: 0.8 dB in gain, 5.7 degrees in phase; y coherence >= 0.59 at the default record's
    #: n_d = 36 averages)
    ERROR_MAX = 0.1

    @property
    def resonance_hz(self) -> np.ndarray:
        """Each bearing's contact resonance on the record: where |P_td,yy,bb| peaks (Hz)."""
        return self.f_hz[np.argmax(np.abs(self.P_yy_um_per_v[:, [0, 1], [0, 1]]), axis=0)]

    def band_hz(self, dt: float) -> tuple[float, float]:
        """f_c,min / 2 .. min(last bin, Nyquist) (Hz)."""
        return float(self.resonance_hz.min() / BAND_FACTOR), float(min(self.f_hz[-1], 0.5 / dt * (1 - 1e-9)))

    def coherence_at(self, f_hz: float) -> float:
        """The smaller y output's multiple coherence at ``f_hz`` (interpolated): how far the FRD
        there is linear in the record's commands (1) rather than noise or nonlinearity (0)."""
        return float(min(np.interp(f_hz, self.f_hz, self.coherence[:, b]) for b in range(2)))

    @property
    def measured(self) -> np.ndarray:
        """(F,) bool: the bins whose relative random error is at most :attr:`ERROR_MAX`."""
        return np.ones(len(self.f_hz), bool) if self.error is None else self.error <= self.ERROR_MAX

    def measured_at(self, f: np.ndarray) -> np.ndarray:
        """(F,) bool: ``f`` lies between (or on) two measured bins, so the interpolated P_td,yy there is."""
        return np.interp(f, self.f_hz, self.measured.astype(float)) >= 1.0

    def bound_at(self, f: np.ndarray) -> np.ndarray:
        """(F,) um/V: the larger of the two neighbouring bins' bounds on sigma_max(P_td,yy) (inf: none)."""
        if self.gain_bound_um_per_v is None:
            return np.full(len(f), np.inf)
        k = np.clip(np.searchsorted(self.f_hz, f), 1, len(self.f_hz) - 1)
        return np.maximum(self.gain_bound_um_per_v[k - 1], self.gain_bound_um_per_v[k])

    def error_at(self, f_hz: float) -> float | None:
        """The y block's relative random error at ``f_hz`` (interpolated; None: not recorded)."""
        return None if self.error is None else float(np.interp(f_hz, self.f_hz, self.error))

    def plant_yy(self, f: np.ndarray) -> np.ndarray:
        """P_td,yy at ``f`` (F, 2, 2) um/V, interpolated linearly between the bins."""
        P = self.P_yy_um_per_v.reshape(len(self.f_hz), 4)
        out = np.stack([np.interp(f, self.f_hz, P[:, k].real) + 1j * np.interp(f, self.f_hz, P[:, k].imag)
                        for k in range(4)], axis=-1)
        return out.reshape(len(f), 2, 2)

    def loop_sv(self, f: np.ndarray, Kyy: np.ndarray, dt: float) -> np.ndarray:
        """sigma_max(P_td,yy K_yy) (F,) for K_yy (F, 2, 2) V/m (the FRD holds the hold and the
        amplifier; ``dt`` unused)."""
        return np.linalg.svd(1e-6 * self.plant_yy(f) @ Kyy, compute_uv=False)[:, 0]

    loop_figure = ContactModel.loop_figure


@dataclass(frozen=True)
class MeasuredContactNyquist(MeasuredContact):
    """The measured contact plant with the generalised Nyquist figure in place of the small gain
    (``stabilise.liftoff_contact_criterion: nyquist``): the loop's figure is the largest magnitude
    x at which an eigenvalue locus lambda_i(f) of L = P_td,yy K_yy crosses the negative real axis,
    over the FRD's whole band f_1 .. f_n (:func:`_largest_crossing`),

        nu = max { |lambda_i(f)| : lambda_i(f) real and negative },       limit 1.

    nu < 1 is the generalised Nyquist condition (:func:`contact_nyquist`) for every scaled loop
    gamma L, 0 < gamma <= 1: as gamma grows from 0 (where the loop in contact is stable: P_td and
    K stable, K's integrators drawn inside the circle) the count can change only where a locus
    gamma lambda_i passes through -1, at gamma = 1 / nu.  So the loop in contact is stable with the
    contact's stiffness lowered by any factor, as it is when the rotor starts to hop (a unilateral
    contact pushes less, on average, than the linear spring), and a gain margin 1 / nu remains.
    It is weaker than the small gain (sigma_max(L) < 1 gives |lambda_i| < 1 at every frequency):
    it asks nothing of the loop's phase away from -180 degrees.  The exact count at gamma = 1 is
    reported beside it (:func:`contact_nyquist`, stabilise.h5 ``liftoff_contact_nyquist_unstable``).

    Measurement error (issue 14, zoo_s0_000: a crossing at a bin of coherence 0.02 gave nu 3.1 for
    every controller): a crossing counts only between measured bins (:attr:`MeasuredContact.ERROR_MAX`
    on the y block's random error eps, :func:`measured_contact`).  Where the FRD is not measured the
    loci are not known, but the record still bounds the plant's gain there, sigma_max(P_td,yy) <= b(f)
    (:func:`ambdesign.identify.contact.contact_frd`, all of y's power taken as the commands' response),
    so no locus can pass -1 there where the small gain on that bound holds,

        beta = max over unmeasured f of b(f) sigma_max(K_yy(f)) < 1,

    and the loop figure is max(nu over the measured bins, beta) (:meth:`loop_parts`), limit 1.
    Where beta >= 1 for the weight search's lift-off LQGi the record cannot judge the stage's own
    design and the rule falls back to the small gain on the rigid model (:func:`choose_liftoff`)."""

    CRITERION = "nyquist"
    #: ~3 points per FRD bin over 10 - 4300 Hz: the crossing is interpolated between points
    n_freq = 1500

    def band_hz(self, dt: float) -> tuple[float, float]:
        """The FRD's bins f_1 .. min(f_n, Nyquist) (Hz): a crossing can lie anywhere the loop is measured."""
        return float(self.f_hz[0]), float(min(self.f_hz[-1], 0.5 / dt * (1 - 1e-9)))

    def loop_parts(self, f: np.ndarray, Kyy: np.ndarray) -> tuple[float, float | None, float, float | None]:
        """(nu, where, beta, where): the largest crossing between measured points of ``f`` (F,) and the
        small gain on the record's bound b(f) at the unmeasured ones (class docstring; 0 and None where
        there are none), for K_yy (F, 2, 2) V/m."""
        ok = self.measured_at(f)
        lam = np.linalg.eigvals(1e-6 * self.plant_yy(f) @ Kyy)
        nu, at = _largest_crossing(lam, f, ok[:-1] & ok[1:])
        if ok.all():
            return nu, at, 0.0, None
        gain = 1e-6 * self.bound_at(f[~ok]) * np.linalg.svd(Kyy[~ok], compute_uv=False)[:, 0]
        k = int(np.argmax(gain))
        return nu, at, float(gain[k]), float(f[~ok][k])

    def loop_figure(self, f: np.ndarray, Kyy: np.ndarray, dt: float) -> tuple[float, float]:
        """max(nu, beta) (class docstring) and where (Hz; the band's lower end where neither applies)."""
        nu, at, beta, at_b = self.loop_parts(f, Kyy)
        if beta > nu:
            return beta, at_b
        return nu, float(f[0]) if at is None else at

    def unmeasured_gain(self, K: ct.StateSpace, dt: float) -> float:
        """beta of ``K`` (class docstring) on :func:`contact_loop_gain`'s refined grid."""
        return self.loop_parts(*_loop_grid(K, self, dt, refine=True))[2]

    def metrics(self) -> dict:
        """stabilise.h5's record of what the FRD measures: the error bound, the bins above it, their band."""
        bad = ~self.measured
        return {"liftoff_contact_error_max": self.ERROR_MAX, "liftoff_contact_bins": int(len(self.f_hz)),
                "liftoff_contact_unmeasured_bins": int(bad.sum()),
                "liftoff_contact_unmeasured_hz_min": float(self.f_hz[bad].min()) if bad.any() else None,
                "liftoff_contact_unmeasured_hz_max": float(self.f_hz[bad].max()) if bad.any() else None}


def measured_contact(u: np.ndarray, y: np.ndarray, dt: float) -> MeasuredContact:
    """The measured contact model from the record on the touchdown bearings: the contact FRD
    (:func:`ambdesign.identify.contact.contact_frd`) from each bearing's y force command
    (u_y,b = r_y . [v_b, w_b], :func:`ambdesign.bench.spindle.rot45`) to the four sensors, its y
    block kept, on the bins the record excites (:attr:`ambdesign.identify.contact.ContactFRD.excited`),
    with what the record says of its error per bin: the y block's relative random error

        eps(f) = ||sigma_yy(f)||_F / (sqrt(2) ||P_td,yy(f)||_F)

    (sigma_ij the H1 elements' complex standard deviations, :attr:`~ambdesign.identify.contact.ContactFRD.std`;
    with one input B&P's sqrt(1 - gamma^2) / (|gamma| sqrt(2 n_d))), and the bound
    sigma_max(P_td,yy) <= b(f) = sqrt(b_yf^2 + b_yr^2) from the y rows' bounds
    (:attr:`~ambdesign.identify.contact.ContactFRD.row_bound`).

    Parameters
    ----------
    u : ndarray, shape (N, 4)
        Commands [v_f, w_f, v_r, w_r] (V) of the record (plant.h5 ``experiments/contact``).
    y : ndarray, shape (N, 4)
        Sensor readings [x_f, y_f, x_r, y_r] (um).
    dt : float
        Sample time (s).
    """
    from ..identify.contact import contact_frd

    r_y = rot45()[:, 1]
    u = np.asarray(u, float)
    frd = contact_frd(np.stack([u[:, :2] @ r_y, u[:, 2:] @ r_y], axis=1), y, dt)
    k = frd.excited  # only where the record excites the plant (a PRBS's spectrum falls to its nulls)
    P = np.asarray(frd.P, complex)[k][:, [1, 3], :]
    std = frd.std[k][:, [1, 3], :]
    error = np.linalg.norm(std, axis=(1, 2)) / (np.sqrt(2.0) * np.maximum(np.linalg.norm(P, axis=(1, 2)), 1e-300))
    bound = np.linalg.norm(frd.row_bound[k][:, [1, 3]], axis=1)  # sigma_max <= Frobenius <= sqrt(sum of row bounds^2)
    return MeasuredContact(np.asarray(frd.f_hz, float)[k], P, np.asarray(frd.coherence, float)[k][:, [1, 3]],
                           error, bound)


def contact_models(plant, u_g, record: dict | None, dt: float, kind: str, criterion: str = "small_gain"
                   ) -> tuple["MeasuredContact | None", "ContactModel | MeasuredContact | None"]:
    """(the measured model the rule uses, or None: the rigid one; the other model, or None) for
    ``stabilise.liftoff_contact_model`` ``kind``: the measured model (:func:`measured_contact`)
    where ``kind`` is 'measured' and plant.h5 has the contact ``record`` (u, y), with the rigid
    :func:`contact_model` beside it; else the rigid model, with the measured one beside it where
    the record exists.  ``criterion`` (``stabilise.liftoff_contact_criterion``) 'nyquist' makes the
    measured model the rule uses a :class:`MeasuredContactNyquist` (its figure nu, not kappa)."""
    measured = measured_contact(record["u"], record["y"], dt) if record else None
    if kind == "measured" and measured is not None:
        if criterion == "nyquist":
            measured = MeasuredContactNyquist(measured.f_hz, measured.P_yy_um_per_v, measured.coherence,
                                              measured.error, measured.gain_bound_um_per_v)
        return measured, contact_model(plant, u_g)
    return None, measured


def contact_model(plant, u_g) -> ContactModel | None:
    """The contact loop data from the recipe's plant section and the standstill command.

    Parameters
    ----------
    plant : recipe plant section
        A bench or FE plant (bearings, amplifier, touchdown, gravity); anything else (a plant file,
        measured records) gives None: no touchdown data.
    u_g : array_like, shape (4,), or None
        Mean command (V) that holds the levitated rotor at the centre at standstill (the standstill
        record's mean command).

    Returns
    -------
    ContactModel or None
        None when the recipe states no touchdown bearing, no gravity (a vertical spindle does not
        rest on its radial touchdown bearings) or no standstill command.
    """
    td = getattr(plant, "touchdown", None)
    g = float(getattr(plant, "gravity_m_per_s2", 0.0) or 0.0)
    if td is None or g <= 0.0 or u_g is None or not np.all(np.isfinite(u_g)):
        return None
    bearings = (plant.front_bearing, plant.rear_bearing)
    cap = np.array([b.capacity_n for b in bearings], float)
    i0 = np.array([b.bias_current_a for b in bearings], float)
    g0 = np.array([b.air_gap_m for b in bearings], float)
    q = td.clearance_um * 1e-6 / np.sqrt(2.0)  # along each actuator axis at 45 degrees
    if np.any(q >= g0):
        return None  # a touchdown clearance beyond the air gap: the stator, not the bearing, stops the rotor
    ki0 = cap / i0  # thesis ch. 2 law at the centre: ki = 4 k_m i_0 / g_0^2 = F_max / i_0
    ki_td = ki0 * 0.5 * ((g0 / (g0 + q)) ** 2 + (g0 / (g0 - q)) ** 2)
    ka = float(plant.amplifier.gain_a_per_v)
    u = np.asarray(u_g, float).reshape(2, 2)  # [v, w] per bearing
    f_y = ki0 * ka * (u @ rot45()[:, 1])  # y force of the hold command per bearing (N)
    m_b = np.abs(f_y) / g
    if np.any(m_b <= 0.0):
        return None
    return ContactModel(ki_td, m_b, ka, float(plant.amplifier.bandwidth_hz), float(td.contact_stiffness_n_per_m),
                        float(td.contact_damping_ns_per_m))


def contact_loop_gain(K: ct.StateSpace, cm: "ContactModel | MeasuredContact", dt: float, n_freq: int | None = None,
                      refine: bool = False, modal: bool = False) -> tuple[float, float]:
    """kappa = max sigma_max(L(jw)) over the contact band (module docstring) and where it peaks.

    Parameters
    ----------
    K : control.StateSpace
        Discrete controller e (um, [x_f, y_f, x_r, y_r]) -> u (V, [v_f, w_f, v_r, w_r]).
    cm : ContactModel or MeasuredContact
        The rigid bearing-mass contact plant (module docstring) or the measured contact FRD's y
        block (:class:`MeasuredContact`): its band and its loop's sigma_max.
    dt : float
        Sample time (s).
    n_freq : int, optional
        Frequency points over the band (linear spacing); None: the model's ``n_freq``.
    refine : bool
        Add, for every lightly damped pole of K (damping ratio below 0.05) in the band, points
        across its half-power width (:func:`ambdesign.stabilise.robust.resonance_grid`), so that a
        sharp peak of the controller between the band's points is sampled at its top.  The
        constrained lift-off search (:func:`ambdesign.stabilise.search.search_contact`) needs it:
        an optimiser could otherwise place such a peak between the points of a fixed grid.
    modal : bool
        K(z) from one eigen-decomposition of K (:func:`ambdesign.lti.freqresp_modal`, its LU
        fallback for a near-defective K) instead of python-control's Hessenberg evaluation
        (:func:`_response`): the same kappa to rounding at half the cost (the bench's lift-off
        LQGi draws: 4e-14 relative, the same peak frequency, 2.8 against 5.9 ms), for
        the constrained search's simplex steps (:func:`ambdesign.stabilise.search.search_contact`),
        whose kept designs are measured without it.

    Returns
    -------
    (float, float)
        kappa (dimensionless) and the frequency of its peak (Hz).
    """
    return cm.loop_figure(*_loop_grid(K, cm, dt, n_freq, refine, modal), dt)


def _loop_grid(K: ct.StateSpace, cm, dt: float, n_freq: int | None = None, refine: bool = False,
               modal: bool = False) -> tuple[np.ndarray, np.ndarray]:
    """The grid f (F,) Hz of :func:`contact_loop_gain` (its parameters) and K_yy (F, 2, 2) V/m on it."""
    f_lo, f_hi = cm.band_hz(dt)
    f = np.linspace(f_lo, f_hi, cm.n_freq if n_freq is None else n_freq)
    if refine and np.asarray(K.A).size:
        from .robust import resonance_grid

        f = resonance_grid(f, np.linalg.eigvals(np.asarray(K.A, float)), dt)
        f = f[(f >= f_lo) & (f <= f_hi)]
    if modal:
        H = np.moveaxis(freqresp_modal(K, f, dt), 0, -1)  # (4, 4, F), V/um
    else:
        H = _response(K, np.exp(1j * (2 * np.pi * f) * dt))  # (4, 4, F), V/um
    return f, _yy_block(H)


def _yy_block(H: np.ndarray) -> np.ndarray:
    """K_yy (F, 2, 2) V/m from K's response ``H`` (4, 4, F) or (4, 4) V/um: each bearing's y force
    command (T_u, along r_y of its [v, w] commands) from the y error channels (S_y)."""
    if H.ndim == 2:
        H = H[:, :, None]
    r_y = rot45()[:, 1]  # y force per unit command along [v, w]; y displacement's [v, w] components
    Tu = np.zeros((2, 4))
    Tu[0, :2], Tu[1, 2:] = r_y, r_y
    Sy = np.zeros((4, 2))
    Sy[1, 0] = Sy[3, 1] = 1.0
    return np.einsum("ij,jkf,kl->fil", Tu, H, Sy) * 1e6


def _response(K: ct.StateSpace, z: np.ndarray) -> np.ndarray:
    """K(z) at the points ``z`` as python-control evaluates it (``K(z)``: slycot TB05AD, one
    Hessenberg reduction, then one Hessenberg solve per point), the same numbers bit for bit
    without its Python overhead per point (issue 19: 8.2 -> 4.6 ms on the bench's 650 points);
    python-control's own call where slycot is missing or TB05AD reports a point too near a pole
    (python-control then falls back to its own solve).  Returns a (ny, nu, F) array."""
    try:
        from slycot import _wrapper
    except ImportError:  # pragma: no cover - slycot is a dependency
        return np.asarray(K(z))
    A, B, C, D = (np.asarray(M, float) for M in (K.A, K.B, K.C, K.D))
    n, m, p = A.shape[0], B.shape[1], C.shape[0]
    z = np.atleast_1d(np.asarray(z, complex))
    if n == 0 or len(z) == 0:
        return np.asarray(K(z))
    at, bt, c_t, g, _, info = _wrapper.tb05ad_ng(n, m, p, z[0], A, B, C)
    if info:
        return np.asarray(K(z))
    out = np.empty((p, m, len(z)), complex)
    out[:, :, 0] = g + D
    for k in range(1, len(z)):
        g, _, info = _wrapper.tb05ad_nh(n, m, p, z[k], at, bt, c_t)
        if info:
            return np.asarray(K(z))
        out[:, :, k] = g + D
    return out


@dataclass(frozen=True)
class ContactGain:
    """kappa on one contact model (:func:`contact_loop_gain` on the refined grid): called, with
    python-control's evaluation of K(z) (:meth:`LiftoffChoice.kappa_of`, bit for bit); ``modal``,
    with K(z) from K's modes (``modal=True``: the same to rounding at half the cost), for the
    simplex steps of :func:`ambdesign.stabilise.search.search_contact`'s polishes."""

    contact: ContactModel
    dt: float

    def __call__(self, K: ct.StateSpace) -> tuple[float, float]:
        return contact_loop_gain(K, self.contact, self.dt, refine=True)

    def modal(self, K: ct.StateSpace) -> tuple[float, float]:
        return contact_loop_gain(K, self.contact, self.dt, refine=True, modal=True)


@dataclass(frozen=True)
class ContactNyquist:
    """The generalised Nyquist count of the contact loop (:func:`contact_nyquist`)."""

    unstable: int  # Z: closed-loop contact poles outside the unit circle (0: stable in contact)
    encirclements: int  # N: clockwise encirclements of the origin by det(I + L) on the whole contour
    open_loop_unstable: int  # P: K's poles outside the unit circle (P_td is stable), integrators not counted
    integrators: int  # K's poles at z = 1 (within the indentation), counted as stable
    crossing: float  # the largest |lambda| where an eigenvalue locus of L crosses the negative real axis
    crossing_hz: float | None  # where (None: no crossing)


#: radius of the contour's indentation about K's integrator poles at z = 1 (a pole within it is an
#: integrator; 1e-6: 0.016 Hz at 10 kHz, well below any closed-loop pole of a lift)
INDENT = 1e-6


def _det_phase(L: np.ndarray) -> np.ndarray:
    """Unwrapped arg det(I + L) (F,) rad along a path of loops ``L`` (F, 2, 2)."""
    return np.unwrap(np.angle(np.linalg.det(np.eye(2)[None] + L)))


def contact_nyquist(K: ct.StateSpace, mc: MeasuredContact, dt: float, n_freq: int = 20000,
                    max_step_rad: float = 0.5) -> ContactNyquist:
    """Generalised Nyquist count of the contact loop L = P_td,yy K_yy on the measured contact FRD
    (MacFarlane & Postlethwaite 1977; Skogestad & Postlethwaite, *Multivariable Feedback Control*,
    2nd ed., theorem 4.9, here for a sampled loop): the closed loop in contact has

        Z = P + N

    poles outside the unit circle, with P the open-loop poles outside it (P_td, the rotor pressed on its
    touchdown bearings, is stable: only K's count) and N the clockwise encirclements of the origin by
    det(I + L(z)) as z runs once, anticlockwise, round the unit circle, indented outwards (radius
    :data:`INDENT`) about K's integrator poles at z = 1, which are so counted as stable (no
    indentation where K has none).

    The contour where the FRD has no bins (it is measured on its excited bins f_1 .. f_n only):

    - below f_1 (and on the indentation, z ~ 1): P_td is its low-frequency asymptote, the contact's
      spring-damper compliance Re P(f_1) + j Im P(f_1) f / f_1 (real at DC; the contact resonances,
      f_c >= 300 Hz, lie far above f_1 ~ 10 Hz, so it is flat there to (f_1 / f_c)^2);
    - above f_n up to the Nyquist frequency: sigma_max(L) < 1 there is required, bounded as
      sigma_max(P(f_n)) sigma_max(K_yy) (P_td no larger than at its last bin: the rotor's mass line
      falls with frequency).  Where it holds, det(I + L) = prod (1 + lambda_i) with every
      |lambda_i| < 1 cannot encircle the origin there, and that arc and its conjugate add
      -2 sum_i arg(1 + lambda_i(f_n)) (principal values) to the phase, whatever P_td does there;
    - the lower half of the circle is the conjugate of the upper one (real P_td, K).

    Parameters
    ----------
    K : control.StateSpace
        The controller (e -> u, 4 x 4, V/um), sampled at ``dt``.
    mc : MeasuredContact
        The measured contact model (P_td,yy in um/V on its bins).
    dt : float
        Sample time (s).
    n_freq : int
        Points on the unit circle up to f_n (refined at K's lightly damped poles and where arg det
        steps by more than ``max_step_rad``).

    Returns
    -------
    ContactNyquist

    Raises
    ------
    ValueError
        Where sigma_max(L) may reach 1 above the FRD's last bin: the FRD's band does not cover the
        loop's crossover, so the count is not defined by the data.
    """
    from .robust import resonance_grid

    poles = np.linalg.eigvals(np.asarray(K.A, float)) if np.asarray(K.A).size else np.zeros(0)
    near_one = np.abs(poles - 1.0) < INDENT
    n_open = int(np.sum((np.abs(poles) > 1.0) & ~near_one))
    f1, fn, f_nyq = float(mc.f_hz[0]), float(mc.f_hz[-1]), 0.5 / dt

    def loop(z: np.ndarray, f: np.ndarray) -> np.ndarray:
        P1 = mc.plant_yy(np.array([f1]))[0]
        P = np.where((f < f1)[:, None, None], P1.real[None] + 1j * P1.imag[None] * (f / f1)[:, None, None],
                     mc.plant_yy(np.clip(f, f1, fn)))
        return 1e-6 * P @ _yy_block(_response(K, z))

    w0 = 2 * np.arcsin(INDENT / 2) if near_one.any() else 0.0  # where the indentation meets the unit circle
    z_ind = 1.0 + INDENT * np.exp(1j * np.linspace(0.0, np.pi / 2 + w0 / 2, 400)) if w0 else np.ones(1)
    f_lo = w0 / (2 * np.pi * dt)
    f = np.unique(np.concatenate([np.geomspace(max(f_lo, 1e-3 * f1), f1, 2000), np.linspace(f1, fn, n_freq),
                                  mc.f_hz, [f_lo]]))
    f = resonance_grid(f, poles, dt)
    f = np.unique(np.concatenate([[f_lo], f[(f >= f_lo) & (f <= fn)]]))
    for _ in range(12):  # refine where arg det(I + L) steps by more than max_step_rad
        step = np.abs(np.diff(_det_phase(loop(np.exp(2j * np.pi * f * dt), f))))
        big = step > max_step_rad
        if not big.any():
            break
        f = np.unique(np.concatenate([f, 0.5 * (f[:-1][big] + f[1:][big])]))
    L_ind = loop(z_ind, np.zeros(len(z_ind)))
    L = loop(np.exp(2j * np.pi * f * dt), f)
    phase = _det_phase(np.concatenate([L_ind, L]))
    # above the last bin: the bound and the closing arc
    f_hi = np.linspace(fn, f_nyq * (1 - 1e-9), 2000)
    bound = (np.linalg.svd(1e-6 * mc.plant_yy(np.array([fn])), compute_uv=False)[0, 0]
             * np.linalg.svd(_yy_block(_response(K, np.exp(2j * np.pi * f_hi * dt))), compute_uv=False)[:, 0])
    if bound.max() >= 1.0:
        raise ValueError(f"the contact loop's gain may reach 1 above the contact FRD's last bin ({fn:.0f} Hz; "
                         f"bound {bound.max():.3g} at {f_hi[np.argmax(bound)]:.0f} Hz): no Nyquist count")
    lam_n = np.linalg.eigvals(L[-1])
    total = 2 * (phase[-1] - phase[0]) - 2 * float(np.sum(np.angle(1.0 + lam_n)))
    n_cw = -int(round(total / (2 * np.pi)))
    crossing, at = _largest_crossing(np.linalg.eigvals(L), f)
    return ContactNyquist(n_open + n_cw, n_cw, n_open, int(near_one.sum()), crossing, at)


def _largest_crossing(lam: np.ndarray, f: np.ndarray, counts: np.ndarray | None = None) -> tuple[float, float | None]:
    """The largest |lambda| (and its frequency) where an eigenvalue locus ``lam`` (F, 2) crosses the
    negative real axis: the factor by which the loop gain may fall before that crossing passes -1
    (the contact loop's gain margin, inverted).  The loci are followed by nearest continuation
    (numpy's eigenvalue order is arbitrary from point to point).  ``counts`` (F - 1,) bool: the
    intervals f_k .. f_k+1 whose crossings count (None: all)."""
    lam = lam.copy()
    for k in range(1, len(lam)):
        if abs(lam[k, 0] - lam[k - 1, 0]) + abs(lam[k, 1] - lam[k - 1, 1]) > \
                abs(lam[k, 1] - lam[k - 1, 0]) + abs(lam[k, 0] - lam[k - 1, 1]):
            lam[k] = lam[k, ::-1]
    a, b = lam[:-1], lam[1:]
    hit = (np.sign(a.imag) != np.sign(b.imag)) & (a.real < 0) & (b.real < 0)
    if counts is not None:
        hit &= np.asarray(counts, bool)[:, None]
    if not hit.any():
        return 0.0, None
    # the real axis crossing, linearly between the two points
    t = np.where(hit, a.imag / np.where(hit, a.imag - b.imag, 1.0), 0.0)
    x = np.where(hit, -(a.real + t * (b.real - a.real)), 0.0)
    k, i = np.unravel_index(np.argmax(x), x.shape)
    return float(x[k, i]), float(f[k] + t[k, i] * (f[k + 1] - f[k]))


#: the rules of :class:`LiftoffChoice` (stabilise.h5 metric ``liftoff_contact_rule``)
RULES = {-1: "no contact check (no touchdown data, gravity or standstill command)",
         0: "the lift-off LQGi of the weight search lifts (contact loop gain below 1)",
         1: "the LQGi lifts (its contact loop gain smaller than the lift-off LQGi's)",
         2: "the lift-off LQGi is kept (no controller below 1); it may chatter",
         3: "the lift-off LQGi of the contact-constrained weight search lifts (below 1, design score within the gate)"}


@dataclass
class LiftoffChoice:
    """Which controller lifts the rotor and the rule's record (:data:`RULES`)."""

    use_lqgi: bool
    rule: int  # a key of RULES
    kappa_liftoff: float | None  # the weight search's lift-off LQGi (unconstrained)
    kappa_lqgi: float | None
    peak_hz_liftoff: float | None
    peak_hz_lqgi: float | None
    resonance_hz: tuple | None
    kappa_initial: float | None = None  # the recipe's levitating controller's (verify's levitate lifts with it)
    contact: ContactModel | None = None
    dt: float | None = None
    #: the contact-constrained search's record (ambdesign.stabilise.search.ContactSearch), when it ran
    search: object | None = None
    search_design_db: float | None = None  # its design's design score (dB), when it found one
    gate_db: float | None = None  # the design-score limit rule 3 applies (stabilise.sensitivity_gate_db)
    #: the contact model the rule did not use (the rigid one beside the measured, or the measured
    #: one beside the rigid where plant.h5 has the record), and its kappa of the lifting controller
    #: (:meth:`with_other`; reported, not used)
    other: "ContactModel | MeasuredContact | None" = None
    kappa_other: float | None = None
    #: the exact Nyquist count of the lifting controller's contact loop (:meth:`with_count`; only
    #: where the criterion is 'nyquist', :class:`MeasuredContactNyquist`)
    nyquist: ContactNyquist | None = None
    #: the measured Nyquist model the rule fell back from (:func:`choose_liftoff`: the record cannot judge the
    #: lift-off LQGi), and that controller's beta on it; None where the rule did not fall back
    fallback: "MeasuredContactNyquist | None" = None
    beta_liftoff: float | None = None

    def with_count(self, lifting) -> "LiftoffChoice":
        """This choice with :func:`contact_nyquist` of the controller that lifts recorded, where the
        rule's figure is the Nyquist one; else unchanged.  ``lifting``: that controller
        (control.StateSpace) or the stage's design holding it (``lifting.lqgi.controller``), read
        only then."""
        if not isinstance(self.contact, MeasuredContactNyquist):
            return self
        K = lifting.lqgi.controller if hasattr(lifting, "lqgi") else lifting
        try:
            return replace(self, nyquist=contact_nyquist(K, self.contact, self.dt))
        except ValueError:  # the FRD's band does not cover the loop's crossover: no count (metric None)
            return self

    def with_other(self, K: ct.StateSpace) -> "LiftoffChoice":
        """This choice with :attr:`other`'s kappa of ``K`` (the controller that lifts) recorded."""
        if self.other is None or self.contact is None:
            return self
        return replace(self, kappa_other=contact_loop_gain(K, self.other, self.dt, refine=True)[0])

    def kappa_of(self, K: ct.StateSpace) -> tuple[float, float]:
        """:func:`contact_loop_gain` of ``K`` on this choice's contact model, on the refined grid."""
        return contact_loop_gain(K, self.contact, self.dt, refine=True)

    @property
    def contact_gain(self) -> "ContactGain":
        """:meth:`kappa_of` as a picklable callable that also has the cheaper modal evaluation
        (:class:`ContactGain`), for the constrained search (:func:`ambdesign.stabilise.search.search_contact`)."""
        return ContactGain(self.contact, self.dt)

    @property
    def kappa(self) -> float | None:
        """kappa of the controller that lifts."""
        if self.rule == 3:
            return self.search.kappa
        return self.kappa_lqgi if self.use_lqgi else self.kappa_liftoff

    @property
    def peak_hz(self) -> float | None:
        """Where the lifting controller's contact loop gain peaks (Hz)."""
        if self.rule == 3:
            return self.search.peak_hz
        return self.peak_hz_lqgi if self.use_lqgi else self.peak_hz_liftoff

    def with_search(self, cs, gate_db: float) -> "LiftoffChoice":
        """This choice after the contact-constrained lift-off search ``cs``
        (:func:`ambdesign.stabilise.search.search_contact`): rule 3 when it found an admissible
        design (kappa below its limit) whose design score (the worst per-axis sensitivity peak on the
        FRD and the design models, rig-visible) is within ``gate_db`` (ISO 14839-3 zone A by default:
        the lift-off LQGi's own gate); else the rule stands, with the search recorded."""
        c = cs.best
        design = None if c is None else float(max([c.frd["peak_axis_db"]] + [m["peak_axis_db"] for m in c.model]))
        # the exact kappa (the Schur solver's design, search_contact's final kappa_of), not only the
        # polish's modal one, must be below the limit for rule 3 to claim it
        ok = design is not None and design <= gate_db and cs.kappa is not None and cs.kappa < cs.kappa_max
        return replace(self, rule=3 if ok else self.rule, use_lqgi=False if ok else self.use_lqgi, search=cs,
                       search_design_db=design, gate_db=float(gate_db))

    def with_liftoff(self, K: ct.StateSpace) -> "LiftoffChoice":
        """This choice with the lift-off LQGi replaced by ``K`` (its gains tuned to the gate,
        :func:`ambdesign.stabilise.search.tune_to_gate`): its contact loop gain recomputed and the
        rule 0/1/2 decided again as :func:`choose_liftoff` does (rule 3 and the search's record
        stand)."""
        kl, fl = self.kappa_of(K)
        rule = 3 if self.rule == 3 else (0 if kl < 1.0 else (1 if self.kappa_lqgi < kl else 2))
        return replace(self, kappa_liftoff=kl, peak_hz_liftoff=fl, rule=rule, use_lqgi=rule == 1)

    def metrics(self) -> dict:
        """stabilise.h5's record of the rule (None where it does not apply; the constrained search's
        record only where it ran).  ``liftoff_contact_model`` names the contact plant kappa is on
        (``rigid``: the bearing-mass model; ``measured``: the contact FRD, with its y coherence
        where kappa peaks); ``liftoff_contact_gain_{rigid,measured}_model`` the other model's
        kappa of the same controller, where both exist."""
        out = {
            "liftoff_contact_model": None if self.contact is None else self.contact.KIND,
            "liftoff_contact_rule": self.rule,
            "liftoff_contact_gain": self.kappa,
            "liftoff_contact_gain_liftoff_lqgi": self.kappa_liftoff,
            "liftoff_contact_gain_lqgi": self.kappa_lqgi,
            "liftoff_contact_gain_initial": self.kappa_initial,
            "liftoff_contact_gain_peak_hz": self.peak_hz,
            "liftoff_contact_resonance_hz_min": None if self.resonance_hz is None else float(min(self.resonance_hz)),
            "liftoff_contact_resonance_hz_max": None if self.resonance_hz is None else float(max(self.resonance_hz)),
        }
        nyq = self.fallback if self.fallback is not None else self.contact
        if isinstance(nyq, MeasuredContactNyquist):
            out["liftoff_contact_criterion"] = self.contact.CRITERION
            out["liftoff_contact_nyquist_unstable"] = None if self.nyquist is None else self.nyquist.unstable
            out["liftoff_contact_fallback"] = int(self.fallback is not None)
            out["liftoff_contact_unmeasured_gain_liftoff_lqgi"] = self.beta_liftoff
            out.update(nyq.metrics())
        if isinstance(self.contact, MeasuredContact):
            out["liftoff_contact_coherence_at_peak"] = (None if self.peak_hz is None else
                                                        self.contact.coherence_at(self.peak_hz))
            if self.contact.error is not None:
                out["liftoff_contact_error_at_peak"] = None if self.peak_hz is None else self.contact.error_at(self.peak_hz)
        if self.other is not None and self.kappa_other is not None:
            out[f"liftoff_contact_gain_{self.other.KIND}_model"] = self.kappa_other
        cs = self.search
        if cs is not None:
            out.update({"liftoff_contact_search_gain": cs.kappa, "liftoff_contact_search_gain_max": cs.kappa_max,
                        "liftoff_contact_search_design_score_db": self.search_design_db,
                        "liftoff_contact_search_evals": cs.evals,
                        "liftoff_contact_search_feasible_random": cs.feasible_random,
                        "liftoff_contact_search_admissible_random": cs.admissible_random,
                        "liftoff_contact_search_cpu_seconds": cs.cpu_s})
            if getattr(cs, "tuned", False):  # its design's gains tuned to the gate (only where that ran)
                out["liftoff_contact_search_tuned"] = 1
        return out

    def message(self) -> str:
        """The stage's log line."""
        if self.rule < 0:
            return "lift-off on the touchdown bearings: no contact check (no touchdown data, gravity or standstill command)"
        kind = ContactModel.KIND if self.contact is None else self.contact.KIND
        nyq = ", its Nyquist crossing nu as the loop gain" if isinstance(self.contact, MeasuredContactNyquist) else ""
        if self.fallback is not None:
            nyq = (f", fallen back from the Nyquist rule on the contact FRD: {int((~self.fallback.measured).sum())} of "
                   f"{len(self.fallback.f_hz)} bins above the error bound {self.fallback.ERROR_MAX:g}, through which "
                   f"the record bounds the lift-off LQGi's loop only by {self.beta_liftoff:.3g}")
        head = (f"lift-off on the touchdown bearings ({kind} contact model{nyq}, contact resonances "
                f"{min(self.resonance_hz):.0f}-"
                f"{max(self.resonance_hz):.0f} Hz): contact loop gain {self.kappa_liftoff:.3f} lift-off LQGi, "
                f"{self.kappa_lqgi:.3f} LQGi; ")
        tail = ("" if self.kappa_initial is None or self.kappa_initial < 1 else
                f"; WARNING the initial controller's is {self.kappa_initial:.3f}: it may chatter on the touchdown "
                f"bearings when it lifts the rotor (verify's levitate)")
        cs = self.search
        found = ("" if cs is None else "; the contact-constrained lift-off search found no feasible design below "
                 f"{cs.kappa_max:g}" if cs.best is None else
                 f"; the contact-constrained lift-off search's best ({cs.kappa:.3f}) has design score "
                 f"{self.search_design_db:.2f} dB" + (", its gains tuned," if getattr(cs, "tuned", False) else "")
                 + f" above the gate {self.gate_db:g} dB")
        if self.rule == 0:
            body = "the lift-off LQGi lifts (below 1)"
        elif self.rule == 1:
            body = ("WARNING the lift-off LQGi would chatter on the touchdown bearings (at or above 1)" + found
                    + ": the LQGi lifts (smaller)" + ("" if self.kappa_lqgi < 1 else ", itself not below 1"))
        elif self.rule == 2:
            body = ("WARNING neither is below 1" + found + ": the lift-off LQGi is kept (smaller); it may chatter on "
                    "the touchdown bearings")
        else:
            body = ("the lift-off LQGi would chatter on the touchdown bearings (at or above 1): the lift-off LQGi "
                    f"searched again with the contact loop gain as a constraint lifts ({self.kappa:.3f} at "
                    f"{self.peak_hz:.0f} Hz, design score {self.search_design_db:.2f} dB within the gate "
                    f"{self.gate_db:g} dB" + (", its gains tuned to the gate with the contact loop gain kept below 1"
                                              if getattr(cs, "tuned", False) else "") + ")")
        count = ("" if self.nyquist is None else f"; the lifting controller's contact loop (Nyquist count): "
                 f"{self.nyquist.unstable} closed-loop pole(s) outside the unit circle")
        return head + body + tail + count


def choose_liftoff(plant, u_g, K_liftoff: ct.StateSpace, K_lqgi: ct.StateSpace, dt: float,
                   K_initial: ct.StateSpace | None = None, models: tuple | None = None) -> LiftoffChoice:
    """The controller that lifts the rotor off its touchdown bearings: the lift-off LQGi when its
    contact loop gain :func:`contact_loop_gain` (on the refined grid) is below 1 (rule 0); else the
    one of the lift-off LQGi and the LQGi with the smaller contact loop gain (rule 1: the LQGi then
    lifts and the hand-over is to itself; rule 2: the lift-off LQGi kept).  Rules 1 and 2 are
    provisional: the stage then runs the contact-constrained lift-off search
    (:func:`ambdesign.stabilise.search.search_contact`, with :meth:`LiftoffChoice.kappa_of`) and
    :meth:`LiftoffChoice.with_search` makes it rule 3 where that search's design qualifies.

    Parameters
    ----------
    plant : recipe plant section
    u_g : array_like, shape (4,), or None
        Standstill command (V) of the records.
    K_liftoff, K_lqgi : control.StateSpace
        The two designed controllers (e -> u).
    dt : float
        Sample time (s).
    K_initial : control.StateSpace, optional
        The recipe's levitating controller: its contact loop gain is recorded (and warned about
        from 1 up), not acted on (the user's controller is not the stage's to change).
    models : (MeasuredContact or None, model or None), optional
        :func:`contact_models`: the measured contact model kappa is on instead of the rigid
        :func:`contact_model` (None: the rigid one), and the other model, whose kappa of the
        lifting controller :meth:`LiftoffChoice.with_other` records.

    Returns
    -------
    LiftoffChoice
        rule -1 (and the lift-off LQGi) when neither a measured nor a rigid contact model exists.

    Notes
    -----
    The Nyquist rule on the contact FRD (:class:`MeasuredContactNyquist`) falls back to the small gain
    on the rigid model (its ``other``, the measured model then beside it) where the record cannot judge
    the weight search's lift-off LQGi: its loop through the FRD's unmeasured bins, bounded by the
    record's output power, may reach 1 (beta >= 1).  There no crossing the rule could count is known,
    and a search constrained by that bound would refuse designs for the record's noise.
    """
    measured, other = (None, None) if models is None else models
    fallback = beta = None
    if isinstance(measured, MeasuredContactNyquist):
        beta = measured.unmeasured_gain(K_liftoff, dt)
        if beta >= 1.0 and isinstance(other, ContactModel):  # the rigid model decides, the FRD beside it
            fallback, measured, other = measured, other, measured
    cm = measured if measured is not None else contact_model(plant, u_g)
    if cm is None:
        return LiftoffChoice(False, -1, None, None, None, None, None)
    kl, fl = contact_loop_gain(K_liftoff, cm, dt, refine=True)
    kq, fq = contact_loop_gain(K_lqgi, cm, dt, refine=True)
    rule = 0 if kl < 1.0 else (1 if kq < kl else 2)
    ki = None if K_initial is None else contact_loop_gain(K_initial, cm, dt, refine=True)[0]
    return LiftoffChoice(rule == 1, rule, kl, kq, fl, fq, tuple(float(x) for x in cm.resonance_hz), ki, cm, float(dt),
                         other=other, fallback=fallback, beta_liftoff=beta)
