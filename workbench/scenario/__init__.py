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

A loaded scenario is a :class:`Scenario`: parsed and validated once, immutable (tables are
read-only :class:`Section` objects, lists tuples), read by attribute
(``scenario.level1.T``) or, read-only, by key (``scenario["level1"]["T"]``).
:meth:`Scenario.overlay` gives a changed, validated copy, :meth:`Scenario.to_dict` a
mutable plain dict and :meth:`Scenario.to_toml` the TOML text :func:`load_scenario` reads
back.  The values derived from it (``noise_model``, ``gnss_errors``) are computed once per
scenario object.  :func:`as_scenario` turns what a user gives (a Scenario, a full dict, a
path or a shipped name, ``None``) into a Scenario at the front ends.
"""

from __future__ import annotations

import difflib
import math
import re
import tomllib
from collections.abc import Callable, Iterator, Mapping
from importlib import resources
from pathlib import Path
from typing import Any

__all__ = ["Scenario", "Section", "ScenarioLike", "as_scenario", "load_scenario",
           "default_scenario", "shipped_scenarios", "flatten", "check_values", "toml_text",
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


def _merge(base: dict, user: Mapping, prefix: str, valid: list[str]) -> None:
    """Overlay ``user`` on ``base`` in place, checking every key and type (see the module)."""
    for k, v in user.items():
        key = f"{prefix}{k}"
        if k not in base:
            close = difflib.get_close_matches(key, valid, n=1, cutoff=0.6)
            hint = f"; did you mean {close[0]!r}?" if close else ""
            raise ValueError(f"unknown scenario key {key!r}{hint}")
        b = base[k]
        if isinstance(b, dict):
            if not isinstance(v, Mapping):
                raise ValueError(f"scenario key {key!r} must be a table, got {v!r}")
            _merge(b, v, key + ".", valid)
            continue
        v = _thaw(v)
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


def _missing(base: dict, user: Mapping, prefix: str = "") -> Iterator[str]:
    """Keys of ``base`` (flattened) that ``user`` lacks."""
    for k, b in base.items():
        if k not in user:
            yield f"{prefix}{k}"
        elif isinstance(b, dict) and isinstance(user[k], Mapping):
            yield from _missing(b, user[k], f"{prefix}{k}.")


def _valid_keys(d: dict) -> list[str]:
    return list(flatten(d)) + list(_tables(d))


def _default_dict() -> dict:
    """The shipped default as a fresh plain nested dict."""
    with resources.files("workbench.scenario").joinpath("default.toml").open("rb") as fh:
        return tomllib.load(fh)


def flatten(d: Mapping, prefix: str = "") -> dict[str, Any]:
    """``{"a": {"b": 1}}`` → ``{"a.b": 1}`` (a :class:`Scenario` too; leaves as plain lists)."""
    out: dict[str, Any] = {}
    for k, v in d.items():
        key = f"{prefix}{k}"
        if isinstance(v, Mapping):
            out.update(flatten(v, key + "."))
        else:
            out[key] = _thaw(v)
    return out


def _numbers(key: str, v):
    """(key, number) pairs of a value, descending into lists and tables."""
    if isinstance(v, (bool, str)):
        return
    if isinstance(v, (int, float)):
        yield key, v
    elif isinstance(v, Mapping):
        for k, x in v.items():
            yield from _numbers(f"{key}.{k}", x)
    elif isinstance(v, (list, tuple)):
        for i, x in enumerate(v):
            yield from _numbers(f"{key}[{i}]", x)


def check_values(scenario: Mapping) -> None:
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


def _tables(d: Mapping, prefix: str = ""):
    for k, v in d.items():
        if isinstance(v, Mapping):
            yield f"{prefix}{k}"
            yield from _tables(v, f"{prefix}{k}.")


# ------------------------------------------------------------------------ frozen values
def _freeze(v, path: str):
    """Plain nested value → read-only: tables → :class:`Section`, lists → tuples."""
    if isinstance(v, Mapping):
        return Section._make({k: _freeze(x, f"{path}.{k}" if path else k) for k, x in v.items()},
                             path)
    if isinstance(v, (list, tuple)):
        return tuple(_freeze(x, path) for x in v)
    return v


def _thaw(v):
    """Read-only value → plain mutable one: sections → dicts, tuples → lists (deep copy)."""
    if isinstance(v, Mapping):
        return {k: _thaw(x) for k, x in v.items()}
    if isinstance(v, (list, tuple)):
        return [_thaw(x) for x in v]
    return v


_IMMUTABLE = "a scenario is immutable: use .overlay({...}) for a changed copy"


class Section(Mapping):
    """A read-only table of a :class:`Scenario`: attribute and mapping access to its keys.

    ``section.rate_hz`` and ``section["rate_hz"]`` are the same value; nested tables
    are sections, lists are tuples.  Equal by content, hashable.
    """

    __slots__ = ("_data", "_path")

    @classmethod
    def _make(cls, data: dict, path: str) -> Section:
        obj = object.__new__(cls)
        object.__setattr__(obj, "_data", data)
        object.__setattr__(obj, "_path", path)
        return obj

    def __getattr__(self, name: str):
        if name.startswith("__") or name in Section.__slots__:
            raise AttributeError(name)
        try:
            return self._data[name]
        except KeyError:
            where = f"scenario table {self._path!r}" if self._path else "the scenario"
            close = difflib.get_close_matches(name, list(self._data), n=1, cutoff=0.6)
            hint = f"; did you mean {close[0]!r}?" if close else ""
            raise AttributeError(f"{where} has no key {name!r}{hint}") from None

    def __setattr__(self, name, value):
        raise AttributeError(_IMMUTABLE)

    def __delattr__(self, name):
        raise AttributeError(_IMMUTABLE)

    def __setitem__(self, key, value):
        raise TypeError(_IMMUTABLE)

    def __delitem__(self, key):
        raise TypeError(_IMMUTABLE)

    def __getitem__(self, key: str):
        return self._data[key]

    def __iter__(self) -> Iterator[str]:
        return iter(self._data)

    def __len__(self) -> int:
        return len(self._data)

    def __dir__(self):
        return sorted(set(super().__dir__()) | set(self._data))

    def __eq__(self, other):
        if isinstance(other, Section):
            return type(self) is type(other) and self._data == other._data
        return NotImplemented

    def __hash__(self) -> int:
        return hash(frozenset(self._data.items()))

    def __repr__(self) -> str:
        return f"{type(self).__name__}({self.to_dict()!r})"

    def __copy__(self):
        return self

    def __deepcopy__(self, memo):
        return self

    def __reduce__(self):
        return (Section._make, (self._data, self._path))

    def to_dict(self) -> dict:
        """A deep, mutable plain-dict copy (tables → dicts, tuples → lists)."""
        return _thaw(self)


class Scenario(Section):
    """A validated, immutable scenario: the default's tables with a user's values.

    Built from the merged nested dict (as :func:`load_scenario` reads it, every key of
    the default present) and validated once: unknown keys, wrong types and
    out-of-range values raise the same ``ValueError`` as :func:`load_scenario`.  Tables
    are :class:`Section` objects and lists tuples, so nothing can be changed in place;
    :meth:`overlay` gives a changed copy.

    Access by attribute (``scenario.level1.T``, ``scenario.imu.gyro.noise_density_dps_rthz``)
    or, read-only, by key (``scenario["level1"]["T"]``).  Equal and hashed by content.

    Parameters
    ----------
    data : mapping
        The full nested scenario (a plain dict, or another Scenario).

    Raises
    ------
    ValueError
        For an unknown or missing key, a wrong type or an out-of-range value.

    Examples
    --------
    >>> from workbench.scenario import load_scenario
    >>> sc = load_scenario()
    >>> sc.level1.T == sc["level1"]["T"]
    True
    >>> sc.overlay({"level1": {"T": 2.0}}).level1.T
    2.0
    """

    __slots__ = ("_cache",)

    def __init__(self, data: Mapping):
        if not isinstance(data, Mapping):
            raise ValueError(f"a scenario is a table of tables, got {type(data).__name__}")
        merged = _default_dict()
        _merge(merged, data, "", _valid_keys(merged))
        missing = list(_missing(merged, data))
        if missing:
            raise ValueError(f"scenario key {missing[0]!r} is missing"
                             + (f" (and {len(missing) - 1} more)" if len(missing) > 1 else ""))
        check_values(merged)
        self._init(merged)

    def _init(self, merged: dict) -> None:
        frozen = _freeze(merged, "")
        object.__setattr__(self, "_data", frozen._data)
        object.__setattr__(self, "_path", "")
        object.__setattr__(self, "_cache", {})

    @classmethod
    def _trusted(cls, merged: dict) -> Scenario:
        """A Scenario of a dict already merged on the default and checked (no re-validation)."""
        obj = object.__new__(cls)
        obj._init(merged)
        return obj

    def __reduce__(self):
        return (Scenario._trusted, (self.to_dict(),))

    def overlay(self, changes: Mapping) -> Scenario:
        """A new validated scenario: this one with the nested keys of ``changes`` replaced.

        Parameters
        ----------
        changes : mapping
            Nested like the scenario, e.g. ``{"level1": {"T": 2.0}}``; only the keys given
            change.

        Raises
        ------
        ValueError
            For an unknown key (naming the closest valid one), a wrong type or an
            out-of-range value, as :func:`load_scenario`.
        """
        d = self.to_dict()
        _merge(d, changes, "", _valid_keys(d))
        check_values(d)
        return Scenario._trusted(d)

    def to_toml(self) -> str:
        """The scenario as TOML text; :func:`load_scenario` reads it back to an equal one."""
        return toml_text(self)

    def cached(self, name: str, compute: Callable[[Scenario], Any]) -> Any:
        """``compute(self)``, computed once per scenario object and kept under ``name``.

        The values a scenario derives (its SI noise model, its GNSS error statistics) are
        defined by the layers that use them, which call this:
        :func:`workbench.models.errormodels.noise_model`,
        :func:`workbench.analysis.gnss_errors.gnss_errors`.  A ``compute`` that raises
        caches nothing.
        """
        try:
            return self._cache[name]
        except KeyError:
            value = self._cache[name] = compute(self)
            return value


#: What a user may give where a scenario is expected (:func:`as_scenario`).
ScenarioLike = Scenario | Mapping | str | Path | None


def default_scenario() -> Scenario:
    """The default scenario shipped with the package."""
    return Scenario._trusted(_default_dict())


def load_scenario(path: str | Path | None = None) -> Scenario:
    """Load a scenario: the default, overlaid by the TOML file at ``path`` if given.

    ``path`` may also name a shipped scenario without its suffix (``white_gnss``,
    see :func:`shipped_scenarios`) when no file of that name exists.

    Returns
    -------
    Scenario
        Validated and immutable.

    Raises
    ------
    ValueError
        If the file is missing or invalid, a key is unknown (with the closest
        valid key suggested) or a value has the wrong type.
    """
    scenario = _default_dict()
    if path is None:
        return Scenario._trusted(scenario)
    user = _read_toml(_resolve(path))
    _merge(scenario, user, "", _valid_keys(scenario))
    check_values(scenario)
    return Scenario._trusted(scenario)


def as_scenario(x: ScenarioLike) -> Scenario:
    """A :class:`Scenario` from what a user may give.

    Parameters
    ----------
    x : Scenario, mapping, str, path or None
        A Scenario (returned as is); a full nested dict as :func:`load_scenario` used to
        return (validated); the path of a TOML file overlaid on the default or a shipped
        scenario's name; ``None`` for the default.

    Raises
    ------
    ValueError
        For anything else, or an invalid scenario.
    """
    if isinstance(x, Scenario):
        return x
    if x is None or isinstance(x, (str, Path)):
        return load_scenario(x)
    if isinstance(x, Mapping):
        return Scenario(x)
    raise ValueError(f"a scenario is None, a TOML path, a Scenario or a dict, "
                     f"got {type(x).__name__}")


# ------------------------------------------------------------------------------ TOML writer
_BARE = re.compile(r"[A-Za-z0-9_-]+")
_ESCAPES = {'"': '\\"', "\\": "\\\\", "\b": "\\b", "\t": "\\t", "\n": "\\n", "\f": "\\f",
            "\r": "\\r"}


def _toml_key(k: str) -> str:
    return k if _BARE.fullmatch(k) else _toml_string(k)


def _toml_string(s: str) -> str:
    return '"' + "".join(_ESCAPES.get(c) or (f"\\u{ord(c):04x}" if ord(c) < 0x20 or c == "\x7f"
                                             else c) for c in s) + '"'


def _toml_value(v) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, int):
        return str(v)
    if isinstance(v, float):
        if not math.isfinite(v):
            return ("-" if v < 0 else "") + ("nan" if math.isnan(v) else "inf")
        return repr(v)
    if isinstance(v, str):
        return _toml_string(v)
    if isinstance(v, (list, tuple)):
        return "[" + ", ".join(_toml_value(x) for x in v) + "]"
    if isinstance(v, Mapping):
        return "{ " + ", ".join(f"{_toml_key(k)} = {_toml_value(x)}" for k, x in v.items()) + " }"
    raise ValueError(f"cannot write {v!r} to TOML")


def _toml_table(d: Mapping, prefix: str, lines: list[str]) -> None:
    for k, v in d.items():
        if isinstance(v, Mapping):
            continue
        if isinstance(v, (list, tuple)) and v and isinstance(v[0], Mapping):
            lines.append(f"{_toml_key(k)} = [")
            lines += [f"  {_toml_value(x)}," for x in v]
            lines.append("]")
        else:
            lines.append(f"{_toml_key(k)} = {_toml_value(v)}")
    for k, v in d.items():
        if isinstance(v, Mapping):
            name = f"{prefix}{_toml_key(k)}"
            lines += ["", f"[{name}]"]
            _toml_table(v, name + ".", lines)


def toml_text(scenario: Mapping, header: list[str] | tuple[str, ...] = ()) -> str:
    """A nested scenario (a :class:`Scenario` or a dict) as TOML text.

    Tables become ``[a.b]`` headers, lists of tables lists of inline tables; the
    ``header`` lines (comments) come first.

    Raises
    ------
    ValueError
        For a value TOML cannot hold (``None``, an object).
    """
    lines = list(header)
    _toml_table(scenario, "", lines)
    return "\n".join(lines).strip("\n") + "\n"
