"""Settings of the replay: the training trials, the level-1 settings of each family of
recordings, the estimator names, and where the shared recordings are."""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np

from workbench.estimators.double_deck.engine import CLOSED_DECK
from workbench.estimators.level1 import Level1Config

BROAD_TRAINING = ("02", "07")
#: Level-1 settings for BROAD: the result of ``tune_level1`` on :data:`BROAD_TRAINING`
#: over :data:`TUNING_GRID` with the gyro latency :data:`BROAD_GYRO_DELAY_S` removed
#: (checked by the tests; without it the same grid gave τ = 30 s and a 0.5 m/s² gate).
BROAD_CONFIG = Level1Config(filter="paper3", T=4.0, gv_correction=True, calibration=True,
                            calibration_tau=100.0, turn_threshold=None, accel_gate=1.0,
                            angle_gate=float(np.deg2rad(20.0)))
#: Level-1 settings for flight recordings (a priori, see the module docstring).
FLIGHT_CONFIG = Level1Config(filter="paper3", T=1.0, gv_correction=True, calibration=True,
                             calibration_tau=30.0, turn_threshold=float(np.deg2rad(10.0)))
#: Grid of :func:`tune_level1`: T (s), calibration tau (s), yaw-rate threshold (deg/s),
#: accelerometer gate (m/s²), angle gate (deg), gate low-pass (s); None = off.  The
#: first setting of least cost wins, and None comes first: ties go to the simpler one.
TUNING_GRID = {"T": (2.0, 4.0, 8.0), "calibration_tau": (30.0, 100.0),
               "turn_threshold_dps": (None, 60.0), "accel_gate": (None, 0.5, 1.0, 2.0),
               "angle_gate_deg": (None, 10.0, 20.0), "gate_tau": (None, 0.05)}
#: Latency of BROAD's gyro behind its accelerometer and the optical reference (s): one
#: sample period (3.5 ms at 285.714 Hz), identified by ``identify_gyro_delay`` on
#: :data:`BROAD_TRAINING` over :data:`GYRO_DELAY_GRID` (checked by the tests), removed by
#: causal extrapolation before every level-1 estimator (peers get the raw samples).
BROAD_GYRO_DELAY_S = 0.0035
#: Candidate gyro latencies of ``identify_gyro_delay``, in sample periods.
GYRO_DELAY_GRID = (0.0, 0.25, 0.5, 0.75, 1.0, 1.25, 1.5)
ESTIMATORS = ("paper3_cal", "paper3_cal_nogate", "paper3", "aperiodic", "astatic3", "kf2",
              "paper3_inertial", "paper3_inertial_cal", "av", "paper3_cal_dd", "double_deck",
              "double_deck_oracle")
#: The best any-orientation form on the BROAD tuning trials 02 and 07 (inclination RMS
#: over the two, deg, gyro latency removed: paper3_inertial_cal 0.538, paper3_inertial
#: 0.556, body-frame paper3_cal 1.365; before it was removed 1.207, 1.217, 1.47); chosen
#: on those trials only.  Body-frame forms stay available by name.
DEFAULT_ESTIMATOR = "paper3_inertial_cal"
#: Settings of the closed double deck (``double_deck``): the one record
#: :data:`workbench.estimators.double_deck.engine.CLOSED_DECK` (why each value, there), also
#: the engine's defaults and what the covariance analysis describes.
DD_CLOSED = CLOSED_DECK
#: Window (s) of the closed double deck's in-motion alignment
#: (:func:`workbench.estimators.double_deck.alignment.align_in_motion`): a common in-motion
#: alignment time, not fitted (NaveGo ``imu1``, tilt after the first 10 %: 0.151° at
#: 20 s, 0.144° at 30 s, 0.155° at 40 s; without the stale-heading hold 0.186°,
#: 0.237°, 0.206° — the spread is the realisation of the weakly observable yaw-gyro
#: bias, not a trend).
DD_ALIGNMENT_S = 30.0
#: How late (s) the reference may begin for its first attitude (the closed deck) and
#: its first position and velocity (level 2's INS) to serve as the initial state
#: (ArduPilot's EKF output begins 37 ms after the IMU on the shared log).
REF_START_TOL_S = 0.1
#: Largest weighted residual square per residual (χ²/n) at which the closed deck uses
#: its alignment; above it the model (sensor noise figures, no scale factor, lever arm
#: or latency) does not describe the data and the deck runs unaligned, saying why.
#: NaveGo ``imu1``: 0.90; the seeded simulations: 0.85-1.07.
DD_ALIGNMENT_MAX_CHI2 = 10.0
#: Peers cheap enough for an interactive replay (the ahrs Mahony/Madgwick loops run
#: at ~40-50 µs/sample; the report runs every peer).
FAST_PEERS = ("vqf", "basicvqf", "vqf_offline", "complementary", "imufusion")
#: Filter and T (s) of the GNSS-velocity differentiation of the double-deck estimator.
DD_FILTER, DD_T = "paper3", 0.5
#: Turn mask of the error budget: reference yaw rate above this (rad/s).
BUDGET_TURN_RATE = float(np.deg2rad(5.0))


#: The level-2 estimator whose corrected solution ``--export`` writes (``nav_*``): the
#: steady-state Kalman filter designed from the log's own identified noise.
DEFAULT_LEVEL2_ESTIMATOR = "kf_full"


def data_dir(root: str | Path | None = None) -> Path:
    """The shared recordings folder: ``$WORKBENCH_DATA``, else ``<root>/../shared/data``.

    ``root`` defaults to the project root (the folder above the package).
    Raises ``ValueError`` when the folder does not exist.
    """
    env = os.environ.get("WORKBENCH_DATA")
    if env:
        p = Path(env)
    else:
        # workbench/evaluation/replay/settings.py -> the project root is four levels up
        root = Path(__file__).resolve().parents[3] if root is None else Path(root)
        p = root.parent / "shared" / "data"
    p = p.resolve()
    if not p.is_dir():
        raise ValueError(f"recordings folder {p} not found (set WORKBENCH_DATA)")
    return p


def recordings_in(folder: str | Path) -> list[Path]:
    """Every replayable recording in ``folder``: ``*/*.hdf5``, ``*/*.ulg``, ``*/*.bin``
    (ArduPilot DataFlash), NaveGo IMU files.

    NaveGo ``gnss.mat``/``ref.mat`` are companions, not recordings.  Sorted by path.
    """
    folder = Path(folder)
    out = [p for p in folder.rglob("*") if p.is_file() and (
        p.suffix.lower() in (".hdf5", ".h5", ".ulg", ".csv", ".bin") or
        (p.suffix.lower() == ".mat" and p.stem not in ("gnss", "ref")))]
    return sorted(out)
