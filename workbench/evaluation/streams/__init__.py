"""Checks of a recording's streams: GNSS latency, reference clock offset and IMU mounting.

Three questions are asked of a :class:`~workbench.data.recording.Recording` before any
estimator runs on it:

* **GNSS delay** (:func:`identify_gnss_delay`): by how much do the GNSS fixes lag the
  IMU?  Found from the IMU and the GNSS alone (no reference attitude), by fitting the
  lag that makes the GNSS course increments agree best with the IMU's heading rate
  (gyro and a zero-phase complementary vertical).
* **Reference alignment** (:func:`identify_reference_alignment`): is the reference
  attitude on the IMU's clock, and does it describe the IMU's axes?  Found by
  cross-correlating the gyro rates with the body rates of the reference quaternions
  over a lag grid, jointly with the constant rotation between the two frames
  (Wahba's problem at each lag).
* :func:`check_streams` runs both and words what is wrong as warnings with numbers.

Conventions (one for both delays)
---------------------------------
A delay ``d > 0`` (s) means that a sample stamped ``t`` describes the vehicle at
``t - d``: the stream is late.  :func:`apply_gnss_delay` removes it (stamps ``t - d``).
The mounting rotation ``R`` maps IMU-frame vectors to the reference's body frame,
``v_ref = R v_imu``; roll/pitch/yaw are its 3-2-1 (z-y-x) Euler angles (rad).
The GNSS delay's SD is a delete-one-segment jackknife over contiguous segments of
the recording; the reference's SDs are sandwich (autocorrelation-consistent) estimates
of the linearised fits.  Both grow honestly where the motion gives little to fit.
Everything is SI (s, rad, rad/s, m/s).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from workbench.data.recording import Recording
from workbench.evaluation.streams.gnss_delay import (
    MIN_GNSS_R2,
    DelayEstimate,
    apply_gnss_delay,
    gnss_course_increments,
    horizontal_gyro_bias,
    identify_gnss_delay,
    vertical_rate,
)
from workbench.evaluation.streams.reference import (
    DEFAULT_GYRO_NOISE,
    DEFAULT_GYRO_SCALE,
    ReferenceAlignment,
    identify_reference_alignment,
)

__all__ = [
    "DelayEstimate",
    "ReferenceAlignment",
    "StreamReport",
    "identify_gnss_delay",
    "apply_gnss_delay",
    "identify_reference_alignment",
    "check_streams",
    "vertical_rate",
    "horizontal_gyro_bias",
    "gnss_course_increments",
    "DEFAULT_GYRO_NOISE",
    "DEFAULT_GYRO_SCALE",
    "MIN_GNSS_R2",
]

#: A mounting rotation above this angle (rad) is reported (and more than 3 SD).
MAX_ROTATION_RAD = float(np.deg2rad(2.0))
#: A reference delay above this many IMU sample periods is reported (and more than 3 SD).
MAX_REFERENCE_DELAY_SAMPLES = 2.0
#: A gyro-vs-reference rate residual above this multiple of the gyro noise is reported.
MAX_RESIDUAL_RATIO = 10.0
#: More than this fraction of grid samples dropped as gross outliers is reported.
MAX_TRIM_FRACTION = 0.01

@dataclass(frozen=True, eq=False)
class StreamReport:
    """What :func:`check_streams` found.

    Attributes
    ----------
    gnss_delay : DelayEstimate or None
        None when the recording has no GNSS velocity or position.
    reference : ReferenceAlignment or None
        None when the recording has no reference attitude.
    warnings : list of str
        One sentence per problem, naming it and its number.
    """

    gnss_delay: DelayEstimate | None
    reference: ReferenceAlignment | None
    warnings: list = field(default_factory=list)

    def to_dict(self) -> dict:
        return {"gnss_delay": None if self.gnss_delay is None else self.gnss_delay.to_dict(),
                "reference": None if self.reference is None else self.reference.to_dict(),
                "warnings": list(self.warnings)}


def check_streams(rec: Recording, sensor_model: dict | None = None) -> StreamReport:
    """GNSS delay and reference alignment of a recording, with warnings.

    Warnings are issued when

    * the GNSS delay is significant (:class:`DelayEstimate`);
    * the reference delay exceeds :data:`MAX_REFERENCE_DELAY_SAMPLES` IMU periods and
      3 SD;
    * the IMU-to-reference rotation exceeds :data:`MAX_ROTATION_RAD` and 3 SD (of its
      largest axis);
    * the rate residual after alignment exceeds :data:`MAX_RESIDUAL_RATIO` times what
      the gyro model allows (white noise and scale factor, ``allowed_rms``);
    * more than :data:`MAX_TRIM_FRACTION` of the grid samples had to be dropped as gross
      outliers (``n_trimmed``: an impact, reference glitches).

    Parameters
    ----------
    rec : Recording
    sensor_model : dict, optional
        ``gyro_noise`` (rad/s/√Hz, two-sided S = N²), ``gyro_scale`` (relative SD); see
        :func:`identify_reference_alignment`.

    Returns
    -------
    StreamReport
    """
    warn: list[str] = []
    gd = identify_gnss_delay(rec)
    if gd is not None and gd.significant:
        warn.append(f"GNSS delay {gd.delay_s * 1e3:.0f} ± {gd.sd_s * 1e3:.0f} ms "
                    f"(fixes describe the vehicle {gd.delay_s * 1e3:.0f} ms before their "
                    f"time stamps; GNSS period {gd.gnss_period_s * 1e3:.0f} ms)")
    ra = identify_reference_alignment(rec, sensor_model=sensor_model)
    if ra is not None:
        d, sd = ra.reference_delay_s, ra.reference_delay_sd_s
        if abs(d) > MAX_REFERENCE_DELAY_SAMPLES * ra.imu_period_s and \
                not (np.isfinite(sd) and abs(d) <= 3.0 * sd):
            warn.append(f"reference clock offset {d:.3f} ± {sd:.3f} s relative to the IMU "
                        f"({abs(d) / ra.imu_period_s:.0f} IMU samples; the reference "
                        f"describes the vehicle {d:.3f} s before its time stamps)")
        sdr = float(np.nanmax(ra.rotation_sd_rad)) if np.isfinite(ra.rotation_sd_rad).any() \
            else float("nan")
        if ra.angle_rad > MAX_ROTATION_RAD and not (np.isfinite(sdr) and ra.angle_rad <= 3 * sdr):
            warn.append(f"IMU axes rotated {np.rad2deg(ra.angle_rad):.1f} deg from the "
                        f"reference's (roll {np.rad2deg(ra.roll):.1f}, pitch "
                        f"{np.rad2deg(ra.pitch):.1f}, yaw {np.rad2deg(ra.yaw):.1f} deg)")
        if ra.residual_rms > MAX_RESIDUAL_RATIO * ra.allowed_rms:
            warn.append(f"gyro and reference rates differ by {np.rad2deg(ra.residual_rms):.3g} "
                        f"deg/s RMS after alignment, {ra.residual_rms / ra.allowed_rms:.0f}× "
                        f"what the gyro model allows ({np.rad2deg(ra.allowed_rms):.3g} deg/s "
                        f"at {ra.grid_rate_hz:.0f} Hz, noise and scale factor)")
        if ra.n_trimmed > MAX_TRIM_FRACTION * (ra.n_used + ra.n_trimmed):
            warn.append(f"{ra.n_trimmed} of {ra.n_used + ra.n_trimmed} grid samples "
                        f"({100.0 * ra.n_trimmed / (ra.n_used + ra.n_trimmed):.1f} %) where gyro "
                        f"and reference disagree grossly were left out of the alignment")
    return StreamReport(gnss_delay=gd, reference=ra, warnings=warn)
