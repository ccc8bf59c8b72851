"""The level-1 estimators :func:`workbench.evaluation.replay.replay` runs, as objects, the
provenance of their settings (:class:`Tuning`), and the error budget of one of them."""

from __future__ import annotations

import dataclasses
import time
from collections.abc import Mapping
from dataclasses import dataclass, field

import numpy as np

from workbench.evaluation import metrics
from workbench.data.recording import Recording
from workbench.estimators.level1 import Level1Config
from workbench.scenario import Scenario, as_scenario, load_scenario
from workbench.evaluation.replay.levels import (
    REST_ACCEL_TOL,
    REST_GNSS_SPEED,
    inertial_outputs,
    uniform_imu,
    double_deck_correction,
    gnss_problems,
    run_level1,
)
from workbench.evaluation.replay.settings import (
    BROAD_CONFIG,
    BROAD_GYRO_DELAY_S,
    BROAD_TRAINING,
    BUDGET_TURN_RATE,
    DD_ALIGNMENT_MAX_CHI2,
    DD_ALIGNMENT_S,
    DD_CLOSED,
    DD_FILTER,
    DD_T,
    DEFAULT_ESTIMATOR,
    FLIGHT_CONFIG,
    REF_START_TOL_S,
)
from workbench.data.sensor import levelled_down, realised_biases
from workbench.data.sensor_model import file_sensor_model, sensor_model

def level1_configs(rec: Recording, scenario: Scenario | Mapping | None = None
                   ) -> dict[str, Level1Config]:
    """Level-1 configuration of each body-frame estimator for this recording.

    ``kf2`` is designed from the level-1 noise of ``scenario`` (default: the
    shipped scenario, loaded at this call).
    """
    base = Tuning.for_recording(rec).config
    noise = _level1_noise(scenario)
    return {n: e.config(base, noise) for n, e in ESTIMATOR_OBJECTS.items()
            if isinstance(e, BodyFrameEstimator)}


def _level1_noise(scenario: Scenario | Mapping | None = None):
    """Level-1 noise of ``scenario`` (default the shipped one, read at this call)."""
    from workbench.models.errormodels import noise_model

    return noise_model(as_scenario(scenario)).level1



# ------------------------------------------------------------------------------ estimators

@dataclass(frozen=True)
class Tuning:
    """Where the level-1 settings of a replay came from (SI units).

    Attributes
    ----------
    config : Level1Config
        The settings (T, τ, threshold, gates) of the recording's family.
    method : {"tune_level1", "a_priori"}
        Chosen by :func:`tune_level1` on :attr:`tuned_on`, or fixed before seeing data.
    tuned_on : tuple of str
        Recordings the settings were chosen on (empty for ``a_priori``).
    is_training_data : bool
        Whether this recording is one of them.
    reason : str
        One line on the choice.
    gyro_delay : float
        Latency of the gyro behind the accelerometer and the reference (s), removed
        before every level-1 estimator (``gyro_delay`` of :func:`run_level1`); 0 for flights.
    """

    config: Level1Config
    method: str
    tuned_on: tuple = ()
    is_training_data: bool = False
    reason: str = ""
    gyro_delay: float = 0.0

    @classmethod
    def for_recording(cls, rec: Recording) -> "Tuning":
        """The settings of ``rec``'s family: BROAD tuned, flights a priori."""
        if rec.kind == "broad":
            return cls(BROAD_CONFIG, "tune_level1", tuple(f"broad/{p}" for p in BROAD_TRAINING),
                       rec.name[:2] in BROAD_TRAINING,
                       "TUNING_GRID on the BROAD rotation trials, gyro latency identified on the "
                       "same trials; the other trials are test data", BROAD_GYRO_DELAY_S)
        return cls(FLIGHT_CONFIG, "a_priori", (), False,
                   "T = scenario default; threshold 10 deg/s > 3 deg/s gyro turn-on bias and "
                   "< 20 deg/s turn rate; no acceleration gate")

    def to_dict(self) -> dict:
        c = self.config
        def deg(x):
            return None if x is None else float(np.rad2deg(x))

        src = (f"tuned by tune_level1 on {', '.join(self.tuned_on)}" if self.method ==
               "tune_level1" else "a priori (not tuned on data)") + f": {self.reason}"
        return {"T": c.T, "calibration_tau": c.calibration_tau,
                "turn_threshold_dps": deg(c.turn_threshold), "accel_gate_mps2": c.accel_gate,
                "angle_gate_deg": deg(c.angle_gate), "gate_tau": c.gate_tau,
                "gate_timeout_s": c.gate_timeout, "method": self.method,
                "tuned_on": list(self.tuned_on), "is_training_data": self.is_training_data,
                "reason": self.reason, "source": src, "gyro_delay_s": self.gyro_delay}


@dataclass
class Level1Output:
    """One estimator's output at the recording's samples (SI, sensor axes).

    ``down`` (n, 3); ``turning`` (n,) bool or None; ``gyro_bias``, ``accel_bias``
    (n, 3) rad/s and m/s² or None; ``info``: settings and start-up facts; ``yaw``
    (n,) rad, the estimator's own heading where it has one (the closed double deck).
    """

    down: np.ndarray
    turning: np.ndarray | None = None
    gyro_bias: np.ndarray | None = None
    accel_bias: np.ndarray | None = None
    info: dict = field(default_factory=dict)
    yaw: np.ndarray | None = None


class Context:
    """A recording, its level-1 settings and the outputs computed so far (by name)."""

    def __init__(self, rec: Recording, config: Level1Config, gyro_delay: float = 0.0):
        self.rec, self.config, self.gyro_delay, self.outputs = rec, config, gyro_delay, {}
        self._noise = None

    @property
    def level1_noise(self):
        """The shipped scenario's level-1 noise (designed filters), read once per replay."""
        if self._noise is None:
            self._noise = _level1_noise()
        return self._noise

    def output(self, est: "Estimator") -> Level1Output:
        if est.name not in self.outputs:
            self.outputs[est.name] = est.run(self)
        return self.outputs[est.name]


@dataclass(frozen=True)
class Estimator:
    """A level-1 estimator that :func:`replay` can run on a recording.

    Subclasses implement :meth:`run`; :meth:`unavailable` says why a recording
    cannot feed it (None: it can).
    """

    name: str
    any_orientation: bool = False

    def unavailable(self, rec: Recording) -> str | None:
        return None

    def run(self, ctx: Context) -> Level1Output:  # pragma: no cover - abstract
        raise NotImplementedError


@dataclass(frozen=True)
class BodyFrameEstimator(Estimator):
    """:func:`workbench.estimators.level1.estimate` in body axes with a variant of the
    recording's settings: ``calibration``, ``gate`` on/off and the ``filter``."""

    calibration: bool = True
    gate: bool = True
    filter: str = "paper3"

    def config(self, base: Level1Config, noise=None) -> Level1Config:
        """``base`` with this variant; a designed filter (``kf2``) is designed from
        ``noise`` (:class:`~workbench.models.errormodels.Level1Noise`; default the
        shipped scenario's)."""
        from workbench.analysis import designs

        filt = self.filter
        if filt in designs.designed_names():
            filt = designs.level1_filter(filt, noise if noise is not None else _level1_noise())
        c = dataclasses.replace(base, calibration=base.calibration and self.calibration,
                                filter=filt)
        if not self.gate:
            c = dataclasses.replace(c, accel_gate=None, angle_gate=None, gate_timeout=None,
                                    gate_tau=None)
        return c

    def run(self, ctx: Context) -> Level1Output:
        r = run_level1(ctx.rec, self.config(ctx.config, ctx.level1_noise),
                       gyro_delay=ctx.gyro_delay)
        return Level1Output(r.down, r.turning, r.gyro_bias)


@dataclass(frozen=True)
class InertialEstimator(Estimator):
    """The paper's formula in the gyro-propagated frame (``scheme``: with turn
    disconnection and in-flight calibration), :func:`run_inertial`."""

    scheme: bool = False

    def run(self, ctx: Context) -> Level1Output:
        d, b0, turning = inertial_outputs(ctx.rec, ctx.config, self.scheme, ctx.gyro_delay)
        return Level1Output(d, turning, info={"inertial_gyro_bias_dps": b0})


@dataclass(frozen=True)
class AccelVertical(Estimator):
    """The accelerometer vertical ``−f/|f|`` alone."""

    def run(self, ctx: Context) -> Level1Output:
        return Level1Output(ctx.rec.accel_down)


@dataclass(frozen=True)
class BodyDoubleDeck(Estimator):
    """``paper3_cal`` whose AV is corrected by ``â_b`` (open loop), rotated into the body
    with the closed double deck's own heading (no reference)."""

    first_pass: str = "paper3_cal"

    def unavailable(self, rec: Recording) -> str | None:
        if rec.gnss is None or rec.gnss.velocity_ned is None or not rec.frd:
            return "needs GNSS velocity and FRD axes"
        p = gnss_problems(rec)
        return "; ".join(p) if p else None

    def run(self, ctx: Context) -> Level1Output:
        first = ESTIMATOR_OBJECTS[self.first_pass]
        yaw = ctx.output(ESTIMATOR_OBJECTS["double_deck"]).yaw
        corr = double_deck_correction(ctx.rec, ctx.output(first).down, yaw=yaw)
        r = run_level1(ctx.rec, first.config(ctx.config, ctx.level1_noise),
                       accel_correction=corr, gyro_delay=ctx.gyro_delay)
        return Level1Output(r.down, r.turning, r.gyro_bias, yaw=yaw,
                            info={"double_deck": {"filter": DD_FILTER, "T": DD_T,
                                                  "heading": "the closed double deck's"}})


#: Trial headings of the in-motion alignment when no reference gives the heading.
HEADING_TRIALS = 12


@dataclass(frozen=True)
class ClosedDoubleDeck(Estimator):
    """The closed double deck (:mod:`workbench.estimators.double_deck.engine`), settings
    :data:`DD_CLOSED`, after an in-motion alignment
    (:func:`workbench.estimators.double_deck.alignment.align_in_motion`) over the first
    ``alignment_s`` seconds.

    Start, from what the aircraft has (``start="aircraft"``, the default): the level of
    the first specific force (prior 2° after an initial rest, 10° otherwise) with the
    heading searched over :data:`HEADING_TRIALS` trials (observable when the window
    holds horizontal acceleration); initial gyro bias from an initial rest when there
    is one; noise figures and bias priors from the log's own samples
    (:func:`workbench.data.sensor_model.sensor_model`).  The alignment fits the gyro
    and accelerometer biases and the initial attitude to the GNSS velocity; the deck
    runs unaligned up to the window's end (what a real-time system shows meanwhile)
    and from there on from the aligned attitude and biases.

    ``start="reference"`` is the diagnostic ``double_deck_oracle``: the reference's
    attitude at the first sample (alignment priors 1° level, 2° azimuth) and the
    file's own error model where it has one (a simulator's truth).  ``start="levelled"``
    (error budget only) replaces the reference's initial down by what levelling the
    accelerometer at rest would give, ``(g d_ref − b_a)/|·|`` with the realised bias
    ``b_a`` (:func:`realised_biases`).

    ``settings`` overrides entries of :data:`DD_CLOSED`; ``alignment_s=None`` runs the
    deck without alignment."""

    settings: dict = field(default_factory=dict, hash=False, compare=False)
    start: str = "aircraft"
    alignment_s: float | None = DD_ALIGNMENT_S

    def unavailable(self, rec: Recording) -> str | None:
        p = gnss_problems(rec)
        if rec.gnss is None or rec.gnss.velocity_ned is None:
            return "needs GNSS velocity"
        ref = rec.reference
        if self.start != "aircraft" and (ref is None or ref.quaternion is None or
                                         ref.time[0] > rec.time[0] + REF_START_TOL_S):
            return "needs a reference attitude at the first sample (a diagnostic of the truth)"
        return "; ".join(p) if p else None

    def run(self, ctx: Context) -> Level1Output:
        from workbench.data.recording import static_mask
        from workbench.core import geometry as kin
        from workbench.estimators.double_deck import alignment
        from workbench.models.double_deck import AlignmentSettings
        from workbench.core.constants import G0, normal_gravity
        from workbench.estimators.double_deck.engine import estimate_double_deck
        from workbench.estimators.level1.inertial import initial_rest_bias

        rec = ctx.rec
        tu, g, a, idx = uniform_imu(rec)
        ref = rec.reference
        C0 = None
        start = "first specific force, heading searched"
        level_sd = 1.0
        if self.start not in ("aircraft", "reference", "levelled"):
            raise ValueError(f"start must be 'aircraft', 'reference' or 'levelled', "
                             f"got {self.start!r}")
        if self.start != "aircraft":       # diagnostics fed with the truth (oracle, budget)
            if not (ref is not None and ref.quaternion is not None and np.all(np.isfinite(
                    ref.quaternion[0])) and ref.time[0] <= rec.time[0] + REF_START_TOL_S and
                    ref.earth_frame in (None, "NED")):
                raise ValueError(f"{rec.name}: a {self.start} start needs a reference "
                                 f"attitude at the first sample")
            C0 = kin.quat_to_dcm(ref.quaternion[:1])[0]
            late = ref.time[0] - rec.time[0]
            start = "reference attitude at the first sample" if late <= 1e-9 else \
                f"reference attitude {1e3 * late:.0f} ms after the first sample"
        if self.start == "levelled":
            C0 = _with_down(C0, levelled_down(rec))
            start, level_sd = "accelerometer-levelled down (realised bias), reference north", 2.0
        # rest: steady IMU (a loose gyro bound: turn-on biases of several deg/s pass) and
        # a GNSS speed below REST_GNSS_SPEED — a steady acceleration or a slow pitch-up
        # looks like rest to the IMU alone (NaveGo starts by accelerating at 3.9 m/s²)
        rest = static_mask(g, a, rec.rate_hz, gyro_tol=0.1, accel_tol=REST_ACCEL_TOL)
        speed = np.linalg.norm(rec.gnss.velocity_ned, axis=1)
        rest &= np.interp(tu, rec.gnss.time, speed) < REST_GNSS_SPEED
        b0 = initial_rest_bias(g, rest, rec.rate_hz)
        org = rec.gnss.origin
        grav = normal_gravity(float(org[0]), float(org[2])) if org is not None else G0
        config = DD_CLOSED.with_(**self.settings)
        gnss = (rec.gnss.time, rec.gnss.velocity_ned)
        W = self.alignment_s
        why = None if W else "off"
        search = 0
        if C0 is None:
            # no reference: the level of the first specific force (2° prior after an
            # initial rest, 10° otherwise: an acceleration tilts it), the heading searched
            C0 = _with_down(np.eye(3), -a[0])
            k = max(2, int(round(0.5 * rec.rate_hz)))
            level_sd = 2.0 if rest[:k].all() else 10.0
            search = HEADING_TRIALS
        if why is None and tu[-1] - tu[0] < 2 * W:
            why = f"recording shorter than twice the {W:g} s window"

        def deck(k0, C, bg, ba, k1=None):
            return estimate_double_deck(tu[k0:k1], g[k0:k1], a[k0:k1], *gnss, gravity=grav,
                                        initial_down=None if C is None else C[2],
                                        initial_north=None if C is None else C[0],
                                        gyro_bias=bg, accel_bias=ba, config=config)

        deck(0, C0, b0, None, min(tu.size, 400))  # compile (numba) outside the timing
        if why is None:
            alignment.compile_kernels()
        t_run = time.perf_counter()
        al = None
        sm = None
        fnotes: list = []
        if why is None:
            sm = (file_sensor_model(rec, fnotes) if self.start != "aircraft" else None) or \
                sensor_model(rec)
            sv = rec.gnss.horizontal_sigma("velocity")
            if sv is None:
                sv = float(load_scenario().gnss.velocity_sigma_mps)
            try:
                aset = AlignmentSettings(
                    window=W, velocity_sigma=sv, gyro_noise=sm["gyro_noise"],
                    accel_noise=sm["accel_noise"],
                    attitude_sd=tuple(np.deg2rad([level_sd, level_sd, 2.0])),
                    gyro_bias_sd=sm["gyro_bias_sd"], accel_bias_sd=sm["accel_bias_sd"],
                    heading_search=search)
                al = alignment.align_in_motion(
                    tu, g, a, *gnss, C0, settings=aset, gravity=grav,
                    latitude=None if org is None else float(org[0]), gyro_bias=b0)
                if search:
                    start += f"; aligned with the heading searched ({search} trials)"
            except (ValueError, np.linalg.LinAlgError) as e:
                why = str(e)
            if al is not None and not (al.chi2 <= DD_ALIGNMENT_MAX_CHI2 and np.all(
                    np.isfinite(al.covariance)) and np.all(np.isfinite(al.attitude_end))):
                why = (f"alignment rejected: chi2/n {al.chi2:.3g} > {DD_ALIGNMENT_MAX_CHI2:g}"
                       " (the velocity model does not describe the data)")
                al = None
        if al is None:
            r = deck(0, C0, b0, None)
            cols = (r.down, r.gyro_bias, r.accel_bias, r.heading_weight, r.yaw)
        else:   # unaligned until the window's end, then from the aligned state
            k = al.end_index
            r0, r = deck(0, C0, b0, None, k), deck(k, al.attitude_end, al.gyro_bias,
                                                    al.accel_bias)
            cols = tuple(np.concatenate([x0, x1]) for x0, x1 in (
                (r0.down, r.down), (r0.gyro_bias, r.gyro_bias),
                (r0.accel_bias, r.accel_bias), (r0.heading_weight, r.heading_weight),
                (r0.yaw, r.yaw)))
        run_s = time.perf_counter() - t_run
        pick = (lambda x: x) if idx is None else (lambda x: x[idx])
        return Level1Output(pick(cols[0]), None, pick(cols[1]), pick(cols[2]),
                            yaw=pick(cols[4]),
                            info={"settings": config.as_dict(), "start": start,
                                  "gravity_mps2": grav, "sensor_model": sm, "notes": fnotes,
                                  "run_s": run_s, "alignment": al,
                                  "alignment_note": why,
                                  "alignment_time_s": None if al is None
                                  else float(tu[al.end_index]),
                                  "initial_gyro_bias_dps": None if b0 is None
                                  else np.rad2deg(b0).tolist(),
                                  "heading_weight": pick(cols[3])})


def _with_down(C: np.ndarray, down: np.ndarray) -> np.ndarray:
    """``C_nb`` whose third row is ``down`` (sensor axes) and whose north is ``C``'s
    north levelled (its east, if north is along ``down``): the attitude a levelled
    start gives with a known heading; ``C = I`` takes the sensor x axis as north, as
    :func:`workbench.estimators.double_deck.engine.estimate_double_deck` does by default."""
    d = down / np.linalg.norm(down)
    n = C[0] - (C[0] @ d) * d
    if np.linalg.norm(n) < 1e-6:
        n = C[1] - (C[1] @ d) * d
    n /= np.linalg.norm(n)
    return np.stack([n, np.cross(d, n), d])


#: name -> estimator object (the names :func:`replay` and the CLI accept).
ESTIMATOR_OBJECTS: dict[str, Estimator] = {
    "paper3_cal": BodyFrameEstimator("paper3_cal"),
    "paper3_cal_nogate": BodyFrameEstimator("paper3_cal_nogate", gate=False),
    "paper3": BodyFrameEstimator("paper3", calibration=False),
    "aperiodic": BodyFrameEstimator("aperiodic", calibration=False, filter="aperiodic"),
    "astatic3": BodyFrameEstimator("astatic3", calibration=False, filter="astatic3"),
    "kf2": BodyFrameEstimator("kf2", calibration=False, filter="kf2"),
    "paper3_inertial": InertialEstimator("paper3_inertial", any_orientation=True),
    "paper3_inertial_cal": InertialEstimator("paper3_inertial_cal", any_orientation=True,
                                             scheme=True),
    "av": AccelVertical("av", any_orientation=True),
    "paper3_cal_dd": BodyDoubleDeck("paper3_cal_dd"),
    "double_deck": ClosedDoubleDeck("double_deck", any_orientation=True),
    # diagnostic: started from the reference's attitude and the file's own error model
    "double_deck_oracle": ClosedDoubleDeck("double_deck_oracle", any_orientation=True,
                                           start="reference"),
}



# ------------------------------------------------------------------------------ error budget

def error_budget(rec: Recording, down: dict, config: Level1Config,
                 estimator: "Estimator | str" = DEFAULT_ESTIMATOR) -> dict:
    """Error budget of one estimator (default: the default) on a recording with truth.

    Entries (inclination RMS, deg, over the scored samples):
    ``accel_bias_floor_deg`` — the AV of a non-accelerating sensor with the realised
    accelerometer bias ``b_a``: ``∠(d_ref, (g d_ref − b_a)/|·|)``;
    ``turning_fraction`` and the estimator's RMS on turning / straight
    samples (reference yaw rate above :data:`BUDGET_TURN_RATE`) and their shares
    of the mean square; ``without_gyro_bias_deg``, ``without_accel_bias_deg``,
    ``without_both_deg`` — the same estimator re-run with the realised biases
    removed from the sensors (what is left is noise, dynamics and turns).
    """
    from workbench.core.constants import G0

    est = ESTIMATOR_OBJECTS[estimator] if isinstance(estimator, str) else estimator
    bg, ba = realised_biases(rec)
    ref = rec.reference_down_imu
    m = rec.scored_mask
    deg = np.rad2deg
    floor = metrics.inclination_rms(G0 * ref - ba, ref, m)
    yaw = np.unwrap(rec.reference.yaw)
    turning = np.abs(np.gradient(yaw, rec.time)) > BUDGET_TURN_RATE
    e = metrics.inclination_error(down[est.name], ref)
    tot = float(np.mean(e[m] ** 2))
    out = {"estimator": est.name, "gyro_bias_dps": deg(bg).tolist(),
           "accel_bias_mg": (ba / G0 * 1e3).tolist(),
           "accel_bias_floor_deg": deg(floor), "turning_fraction": float(turning[m].mean()),
           "rms_turning_deg": deg(metrics.rms(e, m & turning)),
           "rms_straight_deg": deg(metrics.rms(e, m & ~turning)),
           "share_turning": float(np.sum(e[m & turning] ** 2) / e[m].size / tot),
           "av_rms_turning_deg": deg(metrics.inclination_rms(rec.accel_down, ref, m & turning)),
           "av_rms_straight_deg": deg(metrics.inclination_rms(rec.accel_down, ref, m & ~turning))}
    for key, (og, oa) in (("without_gyro_bias_deg", (bg, 0.0)),
                          ("without_accel_bias_deg", (0.0, ba)),
                          ("without_both_deg", (bg, ba))):
        r2 = dataclasses.replace(rec, gyro=rec.gyro - og, accel=rec.accel - oa)
        d = est.run(Context(r2, config)).down
        out[key] = deg(metrics.inclination_rms(d, ref, m))
    return out


#: Effectively frozen bias channels of :func:`closed_deck_budget` (s): κ ≈ 2e-13.
_FROZEN_TAU = 1e12


def closed_deck_budget(rec: Recording, skip_fraction: float = 0.1,
                       as_run: Level1Output | None = None) -> dict:
    """What the closed double deck's tilt error is made of, on a recording with truth.

    The closed double deck (``double_deck``) as run (with its in-motion alignment),
    without the alignment, and without the alignment but with the recording's
    realised constant biases (:func:`realised_biases`) removed from the sensors and
    the corresponding channels frozen: what is left then is the structure (noise,
    GNSS differencing, heading, dynamics); the difference to the unaligned run, the
    convergence of its bias channels, which the alignment replaces.  Inclination RMS
    (deg) after the first ``skip_fraction`` of the recording (as
    :func:`workbench.evaluation.replay.settled_scores`):

    ``as_run_deg``; ``unaligned_deg`` (alignment off); ``biases_given_deg`` (both
    removed, all bias channels frozen, no alignment); ``gyro_bias_given_deg``,
    ``accel_bias_given_deg`` (one removed, its channel frozen, no alignment);
    ``levelled_start_deg`` (initial down from levelling the accelerometer at rest,
    ``start="levelled"``, aligned); ``first_turn_s`` — when the reference yaw rate first
    exceeds :data:`BUDGET_TURN_RATE`, measured from the start: before it the
    horizontal accelerometer bias is not observable to the deck's channels
    (``|1 − F(jΩ)|`` with Ω = 0), and the tilt carries ``b_h/g``.  When the run was
    aligned: ``alignment_s`` (when the aligned deck starts, from the first sample),
    the alignment's bias errors against the realised biases
    (``alignment_gyro_bias_error_dps``, ``alignment_accel_bias_error_mg``) and its
    posterior SDs (``alignment_gyro_bias_sd_dps``, ``alignment_accel_bias_sd_mg``).

    ``as_run``: the output of the closed deck already run on ``rec`` (:func:`replay`
    passes it); otherwise it is run here.

    Raises
    ------
    ValueError
        No full truth (quaternion and velocity at the IMU samples), or no usable GNSS
        velocity for the closed double deck.
    """
    from workbench.core.constants import G0

    bg, ba = realised_biases(rec)
    base = ESTIMATOR_OBJECTS["double_deck"]
    why = base.unavailable(rec)
    if why is not None:
        raise ValueError(f"{rec.name}: double_deck {why}")
    t_cut = rec.time[0] + skip_fraction * (rec.time[-1] - rec.time[0])
    m = rec.scored_mask & (rec.time >= t_cut)
    ref = rec.reference_down_imu
    frozen_g = {"calibration_tau": _FROZEN_TAU}
    frozen_a = {"accel_bias_tau": _FROZEN_TAU}
    plain = dataclasses.replace(base, alignment_s=None)
    runs = {"as_run_deg": (rec, base if as_run is None else None),
            "unaligned_deg": (rec, plain),
            "biases_given_deg": (dataclasses.replace(rec, gyro=rec.gyro - bg, accel=rec.accel - ba),
                                 dataclasses.replace(plain, settings={**frozen_g, **frozen_a})),
            "gyro_bias_given_deg": (dataclasses.replace(rec, gyro=rec.gyro - bg),
                                    dataclasses.replace(plain, settings=frozen_g)),
            "accel_bias_given_deg": (dataclasses.replace(rec, accel=rec.accel - ba),
                                     dataclasses.replace(plain, settings=frozen_a)),
            "levelled_start_deg": (rec, dataclasses.replace(base, start="levelled"))}
    out = {"estimator": base.name, "skip_fraction": float(skip_fraction)}
    for key, (r2, est) in runs.items():
        o = as_run if est is None else est.run(Context(r2, FLIGHT_CONFIG))
        if key == "as_run_deg":
            as_run = o
        out[key] = float(np.rad2deg(metrics.inclination_rms(o.down, ref, m)))
    yaw_rate = np.abs(np.gradient(np.unwrap(rec.reference.yaw), rec.time))
    turn = yaw_rate > BUDGET_TURN_RATE
    out["first_turn_s"] = float(rec.time[np.argmax(turn)] - rec.time[0]) if turn.any() else None
    al = as_run.info.get("alignment")
    if al is not None:
        sd = np.sqrt(np.diag(al.covariance))
        out.update({"alignment_s": float(as_run.info["alignment_time_s"] - rec.time[0]),
                    "alignment_gyro_bias_error_dps": np.rad2deg(al.gyro_bias - bg).tolist(),
                    "alignment_accel_bias_error_mg": ((al.accel_bias - ba) / G0 * 1e3).tolist(),
                    "alignment_gyro_bias_sd_dps": np.rad2deg(sd[3:6]).tolist(),
                    "alignment_accel_bias_sd_mg": (sd[6:9] / G0 * 1e3).tolist()})
    return out
