"""What ``replay --export`` writes: the attitude of one estimator and the level-2 navigation
solution at every IMU sample, from a :class:`~workbench.evaluation.replay.core.ReplayResult`."""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

if TYPE_CHECKING:
    from workbench.evaluation.replay.core import ReplayResult

__all__ = ["NAV_COLUMNS", "navigation_solution", "export_columns"]


#: The navigation columns of ``--export`` (the default level-2 estimator's solution).
NAV_COLUMNS = ("nav_lat_rad", "nav_lon_rad", "nav_h_m", "nav_vn_m_s", "nav_ve_m_s",
               "nav_vd_m_s")


def navigation_solution(res: ReplayResult, name: str | None = None,
                        ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """The level-2 solution of ``name`` at every IMU sample: latitude, longitude (rad),
    height (m), NED velocity (m/s).

    ``name`` defaults to the replay's
    :attr:`~workbench.evaluation.replay.core.ReplayResult.default_level2_estimator`.
    Horizontal: the INS corrected by the estimator, propagated causally between fixes
    (:meth:`~workbench.evaluation.replay.levels.Level2Run.solution_at`); vertical (height,
    down velocity): the last GNSS fix's, since level 2 is horizontal.  NaN before level 2
    starts.  Shapes (n,), (n,), (n,), (n, 3).
    """
    from workbench.data.geodesy import ned_to_geodetic

    run = res.level2_run
    if run is None:
        raise ValueError(f"{res.recording.name}: level 2 did not run")
    name = res.default_level2_estimator if name is None else name
    rec = res.recording
    x, v = run.solution_at(name, rec.time)
    g = rec.gnss
    j = np.searchsorted(g.time, rec.time, side="right") - 1
    ok = j >= 0
    jj = np.clip(j, 0, None)
    x[:, 2] = np.where(ok, g.position_ned[jj, 2], np.nan)
    v[:, 2] = np.where(ok, g.velocity_ned[jj, 2], np.nan)
    org = g.origin if g.origin is not None else (0.0, 0.0, 0.0)
    lat, lon, h = ned_to_geodetic(x, org)
    return lat, lon, h, v


def export_columns(res: ReplayResult, estimator: str | None = None) -> tuple[list, np.ndarray]:
    """Columns and rows of ``--export``: ``time_s, down_x, down_y, down_z`` then extras.

    ``estimator`` defaults to the replay's
    :attr:`~workbench.evaluation.replay.core.ReplayResult.default_estimator`.
    Extras: ``ref_down_x/y/z`` (NaN where no reference), ``inclination_error_deg``,
    ``av_down_x/y/z``, ``scored`` (0/1), when the estimator disconnects its AV
    ``turning`` (0/1), and, when level 2 ran, :data:`NAV_COLUMNS`
    (:func:`navigation_solution`; NaN before level 2 starts).
    Returns ``(header, array of shape (n, k))``.
    """
    estimator = res.default_estimator if estimator is None else estimator
    if estimator not in res.down or estimator.startswith("peer:"):
        raise ValueError(f"estimator {estimator!r} was not run (ran: "
                         f"{', '.join(k for k in res.down if not k.startswith('peer:'))})")
    rec = res.recording
    ref = rec.reference_down_imu
    cols = [rec.time[:, None], res.down[estimator], ref, res.error_deg(estimator)[:, None],
            rec.accel_down, rec.scored_mask[:, None].astype(float)]
    head = ["time_s", "down_x", "down_y", "down_z", "ref_down_x", "ref_down_y", "ref_down_z",
            "inclination_error_deg", "av_down_x", "av_down_y", "av_down_z", "scored"]
    o = res.outputs.get(estimator)
    if o is not None and o.turning is not None:
        cols.append(o.turning[:, None].astype(float))
        head.append("turning")
    if res.level2_run is not None:
        lat, lon, h, v = navigation_solution(res)
        cols.append(np.column_stack([lat, lon, h, v]))
        head += list(NAV_COLUMNS)
    return head, np.hstack(cols)
