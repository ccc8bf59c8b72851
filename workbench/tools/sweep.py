"""Parameter sweeps: the Monte Carlo of :mod:`workbench.simulation.montecarlo` at every grid point.

A grid is an ordered mapping ``parameter -> list of values``; the points are
their Cartesian product (first parameter varies slowest).  A parameter is

* any numeric scenario key, dotted (``level1.T``, ``level2.T_accel``,
  ``gnss.position_sigma_m``, ``imu.gyro.noise_density_dps_rthz``, ...):
  the value replaces the scenario's (unknown keys are rejected with the
  closest valid key suggested);
* ``sensor_grade``: a factor on every IMU error figure (noise densities, bias
  instabilities, turn-on biases, scale factors of gyro and accelerometer), or
  one of the names of :data:`GRADES`; 1 = the scenario's own sensor;
* ``outage_s``: the GNSS-outage length (s) of the level-2 autonomy check.

Seeds
    ``seed_mode="common"`` (default): every point runs with the same seed —
    common random numbers, so the differences between points are those of the
    parameters, not Monte Carlo noise (a scaled sensor grade scales the same
    noise realisation).  ``"per_point"``: the point's seed is drawn from
    ``SeedSequence([seed, crc32(point)])``, with ``point`` the canonical JSON
    of its parameter values — it depends on the values only, never on the
    grid's size, order, worker count or scheduler.

Execution
    In this process (``workers=1``), on local processes
    (``concurrent.futures.ProcessPoolExecutor``, ``spawn`` start method:
    numba's OpenMP runtime is not fork-safe), or on an existing Dask
    distributed cluster (``scheduler=ADDRESS``, needs the ``dask`` extra).
    Every point is computed by the same pure function :func:`run_point`, so
    the results are identical wherever they run.

Spec file (TOML)::

    runs = 5                       # Monte Carlo runs per point
    seed = 1
    levels = ["level1", "level2"]
    scenario = "short.toml"        # optional overlay, relative to the spec file
    seed_mode = "common"           # or "per_point"
    outage_s = 60.0                # default outage length when outage_s is not swept
    metric = "level1.paper3_calibrated.rms_roll_deg"   # heat-map metric
    [grid]
    "level1.T" = [0.5, 1.0, 2.0]
    sensor_grade = ["consumer", "industrial"]
"""

from __future__ import annotations

import csv
import io
import itertools
import json
import math
import tomllib
import zlib
from collections.abc import Callable
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np

from workbench.core.processes import ignore_sigint
from workbench.scenario import Scenario, ScenarioLike, as_scenario, flatten, load_scenario
from workbench.core.validate import choice, positive

__all__ = ["GRADES", "SENSOR_ERROR_KEYS", "SPECIAL", "LEVELS", "SEED_MODES", "SweepSpec",
           "load_spec", "grid_points", "point_scenario", "point_seed", "run_point", "run_sweep",
           "to_csv", "to_json", "heatmap"]

#: Sensor grades: factor on every IMU error figure of the scenario (1 = MPU-6050 class).
GRADES = {"consumer": 1.0, "industrial": 0.3, "tactical": 0.03}
#: Scenario keys scaled by ``sensor_grade``.
SENSOR_ERROR_KEYS = (
    "imu.gyro.noise_density_dps_rthz", "imu.gyro.bias_instability_dph",
    "imu.gyro.turn_on_bias_dps", "imu.gyro.scale_factor_ppm",
    "imu.accel.noise_density_ug_rthz", "imu.accel.bias_instability_ug",
    "imu.accel.turn_on_bias_mg", "imu.accel.scale_factor_ppm")
#: Parameters that are not scenario keys.
SPECIAL = ("sensor_grade", "outage_s")
LEVELS = ("level1", "level2")
SEED_MODES = ("common", "per_point")


@dataclass(frozen=True)
class SweepSpec:
    """What to sweep.

    Attributes
    ----------
    grid : dict
        Parameter name -> tuple of values (see the module docstring), in order.
    runs : int
        Monte Carlo runs per point.
    seed : int
        Root seed.
    levels : tuple of str
        ``level1`` and/or ``level2``.
    scenario : str or None
        Scenario overlay TOML (None: the shipped default).
    seed_mode : str
        ``common`` or ``per_point``.
    outage_s : float
        Outage length (s) when ``outage_s`` is not a grid parameter.
    metric : str or None
        Heat-map metric (default: the first metric).
    """

    grid: dict = field(default_factory=dict)
    runs: int = 5
    seed: int = 1
    levels: tuple = LEVELS
    scenario: str | None = None
    seed_mode: str = "common"
    outage_s: float = 60.0
    metric: str | None = None

    def validated(self) -> "SweepSpec":
        """Checked copy: ValueError naming the bad field."""
        if not self.grid:
            raise ValueError("the sweep grid is empty: give at least one parameter with values")
        runs = int(self.runs)
        if runs < 1 or runs != self.runs:
            raise ValueError(f"runs must be a positive integer, got {self.runs!r}")
        if not isinstance(self.seed, (int, np.integer)) or isinstance(self.seed, bool) \
                or self.seed < 0:
            raise ValueError(f"seed must be a non-negative integer, got {self.seed!r}")
        levels = tuple(choice("level", lv, LEVELS) for lv in self.levels)
        if not levels:
            raise ValueError("levels must name level1 and/or level2")
        choice("seed_mode", self.seed_mode, SEED_MODES)
        positive("outage_s", self.outage_s)
        base = load_scenario(self.scenario)
        keys = flatten(base)
        grid = {}
        for name, values in self.grid.items():
            vals = values if isinstance(values, (list, tuple)) else [values]
            if not vals:
                raise ValueError(f"grid parameter {name!r} has no values")
            if name == "sensor_grade":
                vals = [_grade(v) for v in vals]
            elif name == "outage_s":
                vals = [positive("outage_s", v) for v in vals]
            else:
                choice("scenario key", name, [k for k, v in keys.items()
                                              if isinstance(v, (int, float))
                                              and not isinstance(v, bool)] + list(SPECIAL))
                for v in vals:
                    if isinstance(v, bool) or not isinstance(v, (int, float)) \
                            or not math.isfinite(v):
                        raise ValueError(f"grid values of {name!r} must be finite numbers, "
                                         f"got {v!r}")
                vals = [float(v) if isinstance(keys[name], float) else v for v in vals]
            if len(set(map(repr, vals))) != len(vals):
                raise ValueError(f"grid parameter {name!r} repeats a value: {list(vals)!r}")
            grid[name] = tuple(vals)
        if "outage_s" in grid and "level2" not in levels:
            raise ValueError("outage_s is swept but level2 is not among the levels")
        return replace(self, grid=grid, runs=runs, levels=levels,
                       outage_s=float(self.outage_s))


def _grade(v) -> float:
    if isinstance(v, str):
        return GRADES[choice("sensor_grade", v, GRADES)]
    return positive("sensor_grade", v)


_SPEC_KEYS = ("grid", "runs", "seed", "levels", "scenario", "seed_mode", "outage_s", "metric")


def load_spec(path: str | Path, **overrides) -> SweepSpec:
    """Read a sweep spec TOML (module docstring); ``overrides`` replace its fields.

    A relative ``scenario`` path is resolved against the spec file's folder.
    """
    path = Path(path)
    try:
        with open(path, "rb") as fh:
            raw = tomllib.load(fh)
    except FileNotFoundError:
        raise ValueError(f"sweep spec not found: {path}") from None
    except tomllib.TOMLDecodeError as exc:
        raise ValueError(f"sweep spec {path} is not valid TOML: {exc}") from None
    for k in raw:
        choice("sweep spec key", k, _SPEC_KEYS)
    if "scenario" in raw:
        sc = Path(raw["scenario"])
        raw["scenario"] = str(sc if sc.is_absolute() else path.parent / sc)
    if "levels" in raw:
        raw["levels"] = tuple(raw["levels"])
    raw.update({k: v for k, v in overrides.items() if v is not None})
    return SweepSpec(**raw).validated()


def grid_points(grid: dict) -> list[dict]:
    """Cartesian product of the grid, first parameter slowest: list of {name: value}."""
    names = list(grid)
    return [dict(zip(names, combo, strict=True)) for combo in itertools.product(*grid.values())]


def _nested(dotted: str, value) -> dict:
    """``"a.b.c", v`` → ``{"a": {"b": {"c": v}}}``."""
    *path, last = dotted.split(".")
    d: dict = {last: value}
    for p in reversed(path):
        d = {p: d}
    return d


def _deep_update(into: dict, changes: dict) -> None:
    for k, v in changes.items():
        if isinstance(v, dict) and isinstance(into.get(k), dict):
            _deep_update(into[k], v)
        else:
            into[k] = v


def point_scenario(base: ScenarioLike, point: dict) -> Scenario:
    """The scenario of one grid point: ``base`` overlaid with the point's values.

    Parameters
    ----------
    base : Scenario, dict, path or None
        The sweep's scenario (anything :func:`workbench.scenario.as_scenario` takes).
    point : dict
        Dotted scenario key or :data:`SPECIAL` name -> value.

    Returns
    -------
    Scenario
        A new, validated scenario (:meth:`workbench.scenario.Scenario.overlay`).
    """
    base = as_scenario(base)
    flat = flatten(base)
    changes: dict = {}
    for name, value in point.items():
        if name == "sensor_grade":
            for k in SENSOR_ERROR_KEYS:
                _deep_update(changes, _nested(k, flat[k] * value))
        elif name != "outage_s":
            _deep_update(changes, _nested(name, value))
    return base.overlay(changes)


def _canonical(point: dict) -> str:
    return json.dumps(point, sort_keys=True, separators=(",", ":"))


def point_seed(seed: int, point: dict, mode: str = "common") -> int:
    """Seed of a grid point (module docstring): ``seed`` or a function of (seed, values)."""
    choice("seed_mode", mode, SEED_MODES)
    if mode == "common":
        return int(seed)
    ss = np.random.SeedSequence([int(seed), zlib.crc32(_canonical(point).encode())])
    return int(ss.generate_state(1, np.uint64)[0] >> np.uint64(1))


def run_point(task: dict) -> dict:
    """Monte Carlo of one grid point: ``task`` = {``scenario`` (Scenario), ``point``, ``seed``,
    ``runs``, ``levels``, ``outage_s``}.  Returns {metric name: float or None}.

    Metrics: ``level1.<estimator>.rms_roll_deg`` / ``rms_pitch_deg``,
    ``level2.<estimator>.rms_x_m`` / ``rms_v_mps``,
    ``level2.outage.<calibrated|uncalibrated>.final_error_m`` / ``autonomy_s``.
    """
    from workbench.simulation import montecarlo, montecarlo_level2

    sc, runs, seed = task["scenario"], task["runs"], task["seed"]
    out: dict = {}
    if "level1" in task["levels"]:
        r = montecarlo.simulate_level1(sc, runs, seed)
        for name, e in r["estimators"].items():   # the sweep's metrics keep their degrees
            out[f"level1.{name}.rms_roll_deg"] = float(np.degrees(e["rms_roll_rad"]))
            out[f"level1.{name}.rms_pitch_deg"] = float(np.degrees(e["rms_pitch_rad"]))
    if "level2" in task["levels"]:
        r = montecarlo_level2.simulate_level2(sc, runs, seed,
                                              outage_durations=(task["outage_s"],), tuned=False)
        for name, e in r["estimators"].items():
            out[f"level2.{name}.rms_x_m"] = e["rms_x_m"]
            out[f"level2.{name}.rms_v_mps"] = e["rms_v_mps"]
        for v in ("calibrated", "uncalibrated"):
            out[f"level2.outage.{v}.final_error_m"] = r["outage"][v]["final_error_m"]
            out[f"level2.outage.{v}.autonomy_s"] = r["outage"][v]["autonomy_s"]
    return {k: (None if v is None or not math.isfinite(float(v)) else float(v))
            for k, v in out.items()}


def _tasks(spec: SweepSpec) -> tuple[list[dict], list[dict]]:
    base = load_scenario(spec.scenario)
    points = grid_points(spec.grid)
    tasks = [{"scenario": point_scenario(base, p), "point": p,
              "seed": point_seed(spec.seed, p, spec.seed_mode), "runs": spec.runs,
              "levels": spec.levels, "outage_s": float(p.get("outage_s", spec.outage_s))}
             for p in points]
    return points, tasks


def run_sweep(spec: SweepSpec, workers: int | None = 1, scheduler: str | None = None,
              progress: Callable[[int, int], None] = lambda done, total: None) -> dict:
    """Run every grid point (see the module docstring for where).

    Parameters
    ----------
    spec : SweepSpec
    workers : int or None
        Local processes (1: this process; None: ``os.cpu_count()``).  Ignored
        with ``scheduler``.
    scheduler : str or None
        Address of a running Dask scheduler (``tcp://host:8786``).

    Returns
    -------
    dict
        ``params`` (names), ``metrics`` (names), ``rows`` (one per point:
        {``point``: {...}, ``seed``: int, ``metrics``: {...}}), ``runs``,
        ``seed``, ``seed_mode``, ``levels``, ``scenario``, ``outage_s``, ``grid``.
        Nothing in it depends on where or how fast it ran.
    """
    import os

    spec = spec.validated()
    points, tasks = _tasks(spec)
    total = len(tasks)
    results: list = [None] * total
    if scheduler is not None:
        from dask.distributed import as_completed

        with connect_scheduler(scheduler) as client:
            futs = client.map(run_point, tasks, pure=False)
            index = {f.key: i for i, f in enumerate(futs)}
            for done, fut in enumerate(as_completed(futs), 1):
                results[index[fut.key]] = fut.result()
                progress(done, total)
    else:
        n = (os.cpu_count() or 1) if workers is None else int(workers)
        if n < 1:
            raise ValueError(f"workers must be at least 1, got {workers!r}")
        if n == 1 or total == 1:
            for i, t in enumerate(tasks):
                results[i] = run_point(t)
                progress(i + 1, total)
        else:
            import multiprocessing
            from concurrent.futures import ProcessPoolExecutor, as_completed as cf_completed

            ctx = multiprocessing.get_context("spawn")
            with ProcessPoolExecutor(max_workers=min(n, total), mp_context=ctx,
                                     initializer=ignore_sigint) as ex:
                futs = {ex.submit(run_point, t): i for i, t in enumerate(tasks)}
                for done, fut in enumerate(cf_completed(futs), 1):
                    results[futs[fut]] = fut.result()
                    progress(done, total)
    metrics = list(results[0])
    rows = [{"point": p, "seed": t["seed"], "metrics": r}
            for p, t, r in zip(points, tasks, results, strict=True)]
    return {"params": list(spec.grid), "metrics": metrics, "rows": rows, "runs": spec.runs,
            "seed": spec.seed, "seed_mode": spec.seed_mode, "levels": list(spec.levels),
            "scenario": spec.scenario, "outage_s": spec.outage_s,
            "grid": {k: list(v) for k, v in spec.grid.items()}}


def to_csv(result: dict) -> str:
    """One row per point: the parameters, the seed, then every metric (empty if undefined)."""
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow([*result["params"], "seed", *result["metrics"]])
    for row in result["rows"]:
        w.writerow([*(row["point"][p] for p in result["params"]), row["seed"],
                    *("" if row["metrics"][m] is None else repr(row["metrics"][m])
                      for m in result["metrics"])])
    return buf.getvalue()


def to_json(result: dict) -> str:
    """Deterministic JSON of the result (same numbers -> same bytes)."""
    return json.dumps(result, indent=1, allow_nan=False) + "\n"


def heatmap(result: dict, metric: str | None = None):
    """Heat map of ``metric`` over the first two parameters (one panel per combination of
    the others, at most 12).  Returns a ``matplotlib.figure.Figure``."""
    from matplotlib.figure import Figure

    metric = result["metrics"][0] if metric is None else choice("metric", metric,
                                                                result["metrics"])
    params, grid = result["params"], result["grid"]
    px = params[0]
    py = params[1] if len(params) > 1 else None
    rest = params[2:]
    combos = list(itertools.product(*(grid[r] for r in rest))) or [()]
    if len(combos) > 12:
        raise ValueError(f"the heat map has {len(combos)} panels (more than 12): sweep at most "
                         f"two parameters beyond the first two, with few values")
    value = {}
    for row in result["rows"]:
        p = row["point"]
        value[tuple(repr(p[k]) for k in params)] = row["metrics"][metric]
    ncol = min(3, len(combos))
    nrow = -(-len(combos) // ncol)
    xs, ys = grid[px], (grid[py] if py else [None])
    fig = Figure(figsize=(max(5.5, 2.0 + 1.1 * len(xs)) * ncol, (1.5 + 0.6 * len(ys)) * nrow),
                 layout="constrained")
    axes = fig.subplots(nrow, ncol, squeeze=False)
    data_all = []
    for combo in combos:
        Z = np.full((len(ys), len(xs)), np.nan)
        for i, yv in enumerate(ys):
            for j, xv in enumerate(xs):
                key = (repr(xv),) + ((repr(yv),) if py else ()) + tuple(map(repr, combo))
                v = value.get(key)
                Z[i, j] = np.nan if v is None else v
        data_all.append(Z)
    finite = np.concatenate([z[np.isfinite(z)] for z in data_all]) if data_all else np.array([])
    vmin, vmax = (float(finite.min()), float(finite.max())) if finite.size else (0.0, 1.0)
    im = None
    for k, (combo, Z) in enumerate(zip(combos, data_all, strict=True)):
        ax = axes[k // ncol][k % ncol]
        im = ax.imshow(Z, origin="lower", aspect="auto", cmap="viridis", vmin=vmin, vmax=vmax)
        ax.set_xticks(range(len(xs)), [f"{x:g}" for x in xs])
        ax.set_xlabel(px)
        if py:
            ax.set_yticks(range(len(ys)), [f"{y:g}" for y in ys])
            ax.set_ylabel(py)
        else:
            ax.set_yticks([])
        for i in range(len(ys)):
            for j in range(len(xs)):
                if np.isfinite(Z[i, j]):
                    ax.text(j, i, f"{Z[i, j]:.3g}", ha="center", va="center", fontsize=8,
                            color="w" if Z[i, j] < (vmin + vmax) / 2 else "k")
        if rest:
            title = ", ".join(f"{r}={c:g}" for r, c in zip(rest, combo, strict=True))
            ax.set_title(title, fontsize=9)
    for k in range(len(combos), nrow * ncol):
        axes[k // ncol][k % ncol].set_visible(False)
    fig.colorbar(im, ax=axes.ravel().tolist(), label=metric)
    fig.suptitle(f"{metric}\n{result['runs']} runs per point, seed {result['seed']} "
                 f"({result['seed_mode']} seeds)", fontsize=10)
    return fig


def connect_scheduler(scheduler: str):
    """A ``dask.distributed.Client`` on an existing scheduler (address ``scheduler``).

    Raises ``ValueError`` naming the problem when dask.distributed is missing or the
    scheduler does not answer within 10 s.
    """
    try:
        from dask.distributed import Client
    except ImportError:
        raise ValueError("--scheduler needs dask.distributed (install the 'dask' extra)") \
            from None
    try:
        return Client(scheduler, timeout="10s")
    except (OSError, TimeoutError) as exc:
        raise ValueError(f"cannot connect to the Dask scheduler at {scheduler!r}: {exc}") \
            from None
