"""Scenario files: the shipped default TOML overlaid by a user's TOML.

A user file may set any key that the default scenario has and no other: an
unknown key raises ``ValueError`` naming it and suggesting the closest valid
key (``imu.gyro.noise_densty_dps_rthz`` → did you mean
``imu.gyro.noise_density_dps_rthz``?).  Values must have the default's type
(an int is accepted where a float is expected).  Every number must be finite
(TOML allows ``nan`` and ``inf``), and rates, time constants, correlation times
and Monte Carlo sizes must be positive (:data:`POSITIVE_KEYS`), noise
magnitudes non-negative (:data:`NONNEGATIVE_KEYS`): a violation raises
``ValueError`` naming the key and the value when the file is loaded, before any
computation.
"""

from __future__ import annotations

import copy

import difflib
import math
import re
import tomllib
from importlib import resources
from pathlib import Path
from typing import Any

__all__ = ["load_scenario", "default_scenario", "shipped_scenarios", "flatten", "check_values",
           "POSITIVE_KEYS", "NONNEGATIVE_KEYS"]

#: Flattened keys (regular expressions, full match) whose value must be > 0.
POSITIVE_KEYS = (r"(.*\.)?rate_hz", r".*correlation_time_s", r".*_tau_s", r"level1\.T",
                 r"level2\.T_\w+", r"level1\.calibration\.tau",
                 r"level1\.turns\.yaw_rate_threshold_dps", r"montecarlo\.(runs|chunk_runs)",
                 r"flight\.transition_s", r"flight\.turbulence\.(corner_hz|components)")
#: Flattened keys whose value must be >= 0 (0 switches the source off).
NONNEGATIVE_KEYS = (r".*noise_density\w*", r".*bias_instability\w*", r".*turn_on_bias\w*",
                    r".*scale_factor_ppm", r".*sigma\w*", r"gnss\.latency_s",
                    r"montecarlo\.seed", r"level2\.accel_error_psd",
                    r"flight\.(initial_speed_mps|turning_threshold_deg)")


def _read_toml(path: Path) -> dict:
    try:
        with open(path, "rb") as fh:
            return tomllib.load(fh)
    except FileNotFoundError:
        raise ValueError(f"scenario file not found: {path}") from None
    except tomllib.TOMLDecodeError as exc:
        raise ValueError(f"scenario file {path} is not valid TOML: {exc}") from None
    except OSError as exc:
        raise ValueError(f"cannot read scenario file {path}: {exc.strerror}") from None


def shipped_scenarios() -> list[str]:
    """Names of the scenario files shipped with the package (``default``, ``white_gnss``...)."""
    return sorted(f.name[:-5] for f in resources.files("workbench.scenario").iterdir()
                  if f.name.endswith(".toml"))


def _resolve(path: str | Path) -> Path:
    """A path as given, or a shipped scenario named without ``.toml`` (e.g. ``white_gnss``)."""
    p = Path(path)
    if p.exists() or p.suffix or str(path) not in shipped_scenarios():
        return p
    with resources.as_file(resources.files("workbench.scenario").joinpath(f"{path}.toml")) as f:
        return Path(f)


def default_scenario() -> dict:
    """The default scenario shipped with the package (a fresh deep copy)."""
    with resources.files("workbench.scenario").joinpath("default.toml").open("rb") as fh:
        return tomllib.load(fh)


def flatten(d: dict, prefix: str = "") -> dict[str, Any]:
    """``{"a": {"b": 1}}`` → ``{"a.b": 1}``."""
    out: dict[str, Any] = {}
    for k, v in d.items():
        key = f"{prefix}{k}"
        if isinstance(v, dict):
            out.update(flatten(v, key + "."))
        else:
            out[key] = v
    return out


def _merge(base: dict, user: dict, prefix: str, valid: list[str]) -> None:
    for k, v in user.items():
        key = f"{prefix}{k}"
        if k not in base:
            close = difflib.get_close_matches(key, valid, n=1, cutoff=0.6)
            hint = f"; did you mean {close[0]!r}?" if close else ""
            raise ValueError(f"unknown scenario key {key!r}{hint}")
        b = base[k]
        if isinstance(b, dict):
            if not isinstance(v, dict):
                raise ValueError(f"scenario key {key!r} must be a table, got {v!r}")
            _merge(b, v, key + ".", valid)
            continue
        if isinstance(b, bool) or isinstance(v, bool):
            ok = isinstance(b, bool) and isinstance(v, bool)
        elif isinstance(b, (int, float)):
            ok = isinstance(v, (int, float))
            if ok and isinstance(b, float):
                v = float(v)
        else:
            ok = isinstance(v, type(b))
        if not ok:
            raise ValueError(
                f"scenario key {key!r} must be of type {type(b).__name__}, got {v!r}")
        base[k] = v


def load_scenario(path: str | Path | None = None) -> dict:
    """Load a scenario: the default, overlaid by the TOML file at ``path`` if given.

    ``path`` may also name a shipped scenario without its suffix (``white_gnss``,
    see :func:`shipped_scenarios`) when no file of that name exists.

    Raises
    ------
    ValueError
        If the file is missing or invalid, a key is unknown (with the closest
        valid key suggested) or a value has the wrong type.
    """
    scenario = default_scenario()
    if path is None:
        return scenario
    user = _read_toml(_resolve(path))
    valid = list(flatten(scenario)) + list(_tables(scenario))
    _merge(scenario, user, "", valid)
    check_values(scenario)
    return scenario


def _numbers(key: str, v):
    """(key, number) pairs of a value, descending into lists and tables."""
    if isinstance(v, (bool, str)):
        return
    if isinstance(v, (int, float)):
        yield key, v
    elif isinstance(v, dict):
        for k, x in v.items():
            yield from _numbers(f"{key}.{k}", x)
    elif isinstance(v, list):
        for i, x in enumerate(v):
            yield from _numbers(f"{key}[{i}]", x)


def check_values(scenario: dict) -> None:
    """Raise ``ValueError`` for a non-finite number or an out-of-range rate/intensity.

    Every number (also inside lists such as ``flight.segments``) must be finite;
    keys matching :data:`POSITIVE_KEYS` must be > 0, keys matching
    :data:`NONNEGATIVE_KEYS` >= 0.  The message names the key and the value.
    """
    for key, v in flatten(scenario).items():
        for k, x in _numbers(key, v):
            if not math.isfinite(x):
                raise ValueError(f"scenario key {k!r} must be finite, got {x!r}")
        if isinstance(v, bool) or not isinstance(v, (int, float)):
            continue
        if any(re.fullmatch(rx, key) for rx in POSITIVE_KEYS) and not v > 0:
            raise ValueError(f"scenario key {key!r} must be positive, got {v!r}")
        if any(re.fullmatch(rx, key) for rx in NONNEGATIVE_KEYS) and not v >= 0:
            raise ValueError(f"scenario key {key!r} must be non-negative, got {v!r}")


def _tables(d: dict, prefix: str = ""):
    for k, v in d.items():
        if isinstance(v, dict):
            yield f"{prefix}{k}"
            yield from _tables(v, f"{prefix}{k}.")


def copy_scenario(s: dict) -> dict:
    """Deep copy (scenarios are plain nested dicts)."""
    return copy.deepcopy(s)
