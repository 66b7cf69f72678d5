r"""The axes of a sweep: ``KEY=VALUES`` parsed and checked, and which keys a controller uses.

``VALUES`` is a comma list of TOML values (``0.1,0.05``, ``true``; bare words are strings:
``lqr,k,kff``), a TOML array (``[[0, 0, ...], [...]]`` for vector values), or a range
``log:a:b:n`` / ``lin:a:b:n`` (``n`` values from ``a`` to ``b``, both included, geometric or
evenly spaced). An array of arrays is one value per inner array; an array of numbers or
strings is one value (``robot.q0=[0,0,-1.57,0,1.57,0]``), as the same text reads in a file.
A key is ``table.key`` of a scenario file (:data:`dqlqr.scenario.SCHEMA`).
"""

from __future__ import annotations

import json
import math
import tomllib
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from dqlqr.errors import InputError

#: Keys used only by some controller kinds (a prefix ending in "." covers a whole table).
CONTROLLER_KEYS: dict[str, frozenset[str]] = {
    "weights.": frozenset({"lqr"}),
    "controller.solver": frozenset({"lqr"}),
    "controller.window": frozenset({"lqr"}),
    "controller.replan": frozenset({"lqr"}),
    "disturbance.modelled": frozenset({"lqr"}),
    "controller.k": frozenset({"k", "kff"}),
    # kff's "current" | "desired", and lqr's true | false (the feed-forward LQR)
    "controller.feedforward": frozenset({"lqr", "kff"}),
}


class SweepError(InputError):
    """A sweep definition or a results file that cannot be used (bad axis, different sweep)."""


@dataclass(frozen=True)
class Axis:
    """One swept key: ``key`` in dotted form (``"weights.r"``) and its values (TOML types)."""

    key: str
    values: tuple[Any, ...]


def parse_values(key: str, spec: str) -> tuple[Any, ...]:
    """The values of ``--over KEY=SPEC``.

    ``log:a:b:n`` is ``n`` numbers from ``a`` to ``b`` (both included, geometric), ``lin:a:b:n``
    the same evenly spaced; ``[[...], [...]]`` is a TOML array of values (vector values:
    ``robot.q0=[[...], [...]]``), a flat ``[...]`` one vector value; anything else a comma list
    whose items are TOML values (``0.1``, ``true``) or, failing that, strings (``lqr``).
    """
    text = spec.strip()
    if text.startswith(("log:", "lin:")):
        return _range(key, text)
    if text.startswith("["):
        try:
            values = tomllib.loads(f"v = {text}")["v"]
        except tomllib.TOMLDecodeError as exc:
            raise SweepError(f"{key}: {text!r} is not a TOML array ({exc})") from None
        if not values:
            raise SweepError(f"{key}: expected at least one value, got an empty array")
        if all(isinstance(v, list) for v in values):
            return tuple(values)
        return (values,)  # one value, as `key = [...]` reads in a scenario file
    items = [item.strip() for item in text.split(",")]
    if not text or any(not item for item in items):
        raise SweepError(
            f"{key}: expected a comma list of values (0.1,0.05), log:a:b:n or lin:a:b:n, "
            f"got {spec!r}"
        )
    return tuple(toml_value(item) for item in items)


def toml_value(item: str) -> Any:
    """``item`` as a TOML value (``0.1``, ``true``, ``[1, 2]``), else the string itself."""
    try:
        return tomllib.loads(f"v = {item}")["v"]
    except tomllib.TOMLDecodeError:
        return item


def _range(key: str, text: str) -> tuple[float, ...]:
    kind, *parts = text.split(":")
    form = f"{kind}:start:stop:count (count >= 1{', start and stop > 0' if kind == 'log' else ''})"
    try:
        if len(parts) != 3:
            raise ValueError
        a, b, n = float(parts[0]), float(parts[1]), int(parts[2])
    except ValueError:
        raise SweepError(f"{key}: expected {form}, got {text!r}") from None
    if n < 1 or not (math.isfinite(a) and math.isfinite(b)) or (kind == "log" and min(a, b) <= 0):
        raise SweepError(f"{key}: expected {form}, got {text!r}")
    if n == 1:
        if a != b:
            raise SweepError(f"{key}: {text!r} has one value but start != stop")
        return (a,)
    values = np.geomspace(a, b, n) if kind == "log" else np.linspace(a, b, n)
    return tuple(float(v) for v in values)


def parse_over(option: str) -> Axis:
    """``"KEY=VALUES"`` (the command line's ``--over``) as an :class:`Axis`."""
    key, sep, spec = option.partition("=")
    if not sep:
        raise SweepError(
            f"--over {option!r}: expected KEY=VALUES, e.g. weights.r=log:1e-4:1:50 or "
            "controller.kind=lqr,k,kff"
        )
    key = key.strip()
    check_key(key)
    return Axis(key, parse_values(key, spec))


def check_key(key: str) -> None:
    """Raise :class:`SweepError` unless ``key`` is ``table.key`` of a scenario file."""
    import difflib

    from dqlqr.scenario.spec import ARRAY_TABLES, SCHEMA

    table, _, name = key.partition(".")
    if table in ARRAY_TABLES and name in SCHEMA[table]:
        raise SweepError(
            f"{key}: a key of the array of tables [[{table}]]; a sweep cannot say which "
            f"entry's {name} to set (sweep a scenario file per value instead)"
        )
    valid = [f"{t}.{k}" for t, keys in SCHEMA.items() for k in keys if t not in ARRAY_TABLES]
    if key not in valid:
        close = difflib.get_close_matches(key, valid, n=1, cutoff=0.5)
        hint = f"; did you mean {close[0]}?" if close else ""
        raise SweepError(
            f"{key}: unknown scenario key; expected table.key, one of {', '.join(valid)}{hint}"
        )


def axes_from(over: Mapping[str, Any] | Sequence[str] | None) -> list[Axis]:
    """Axes from the API's ``{key: values}`` (values a spec string or a sequence) or a list
    of ``"KEY=VALUES"`` strings."""
    if over is None:
        return []
    axes: list[Axis] = []
    if isinstance(over, Mapping):
        for key, values in over.items():
            check_key(key)
            if isinstance(values, str):
                axes.append(Axis(key, parse_values(key, values)))
            else:
                vals = tuple(plain(v) for v in values)
                if not vals:
                    raise SweepError(f"{key}: expected at least one value")
                axes.append(Axis(key, vals))
    else:
        axes = [parse_over(o) for o in over]
    seen = set()
    for axis in axes:
        if axis.key in seen:
            raise SweepError(f"{axis.key}: swept twice; give all its values in one --over")
        seen.add(axis.key)
        shown = [format_value(v) for v in axis.values]
        twice = next((v for i, v in enumerate(shown) if v in shown[:i]), None)
        if twice is not None:  # the same runs twice, and one point on the frontier
            raise SweepError(f"{axis.key}: {twice} is given twice; expected each value once")
    return axes


def plain(v: Any) -> Any:
    """A value as TOML would hold it (numpy scalars and arrays to floats and lists)."""
    if isinstance(v, np.ndarray):
        return v.tolist()
    if isinstance(v, np.generic):
        return v.item()
    return v


def used_by(key: str, kind: str) -> bool:
    """Whether the controller ``kind`` uses the scenario key ``key`` (module docstring)."""
    for prefix, kinds in CONTROLLER_KEYS.items():
        kind = kind.casefold() if isinstance(kind, str) else kind
        if (key.startswith(prefix) if prefix.endswith(".") else key == prefix) and kind in (
            "lqr",
            "k",
            "kff",
        ):
            return kind in kinds
    return True


def format_value(value: Any) -> str:
    """A CSV cell: ``""`` for None, ``repr`` for floats, TOML spelling otherwise."""
    if value is None:
        return ""
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, float):
        return repr(value)
    if isinstance(value, int | str):
        return str(value)
    return json.dumps(value, separators=(",", ":"))
