"""Sweep grids: parsing ``key=v1,v2`` strings and expanding them into compiled groups of runs.

A field declared ``traced`` on the Config (learning rates, tau, gamma, noise...) is traced: all
its values share one compiled program, as rows of the vmapped runs axis. Any other Config
field changes an array shape or the program itself (algorithm, env, hidden widths, batch
size, buffer size, envs, norm), so each of its values is a separate static group, compiled
once and run after the previous one.
"""
from __future__ import annotations

import dataclasses
import itertools
import typing
from dataclasses import dataclass

import jax
import numpy as np

from jaxddpg.config import Config, check_read, reading, traced_fields
from jaxddpg.space import hyper_of

TRACED = traced_fields()
FIELDS = {f.name: f for f in dataclasses.fields(Config)}
_TYPES = typing.get_type_hints(Config)


def _parse_value(key: str, text: str):
    kind = _TYPES[key]
    options = [t for t in typing.get_args(kind) if t is not type(None)]
    if type(None) in typing.get_args(kind):  # int | None: "none" is None, anything else the int
        if text.strip().lower() == "none":
            return None
        (kind,) = options
    try:
        if kind is bool:
            if text.lower() not in ("true", "false", "1", "0"):
                raise ValueError("expected true or false")
            return text.lower() in ("true", "1")
        if kind is int:
            value = float(text)  # accepts 1e6
            if value != int(value):
                raise ValueError("expected an integer")
            return int(value)
        if kind is float:
            return float(text)
        if kind is str:
            return text
        # hidden: widths joined by 'x', e.g. 64x64 or 128x128x64
        return tuple(int(w) for w in text.lower().split("x"))
    except ValueError as e:
        raise ValueError(f"--grid {key}: cannot read {text!r} as {getattr(kind, '__name__', kind)} ({e})") from None


def grid_key(item: str) -> str:
    """The config field a ``key=values`` item names (dashes read as underscores)."""
    return item.partition("=")[0].strip().replace("-", "_")


def parse_grid(items: typing.Sequence[str], base: Config) -> dict[str, list]:
    """``["tau=1e-3,2e-2", "hidden=64x64,128x128"]`` -> {"tau": [0.001, 0.02], "hidden": [(64, 64), ...]}.

    Keys may use dashes or underscores. Every value is checked against the config (on top of
    ``base``) here, so a bad one fails before anything compiles."""
    grid: dict[str, list] = {}
    for item in items:
        _, sep, values = item.partition("=")
        key = grid_key(item)
        if not sep or not values.strip():
            raise ValueError(f"--grid {item!r}: expected key=value1,value2,...")
        if key not in FIELDS:
            raise ValueError(f"--grid {item!r}: unknown config field {key!r}; known: {', '.join(FIELDS)}")
        if key in grid:
            raise ValueError(f"--grid {key} given twice; put all its values in one --grid {key}=a,b,...")
        parsed = [_parse_value(key, v.strip()) for v in values.split(",")]
        if len(set(parsed)) != len(parsed):
            raise ValueError(f"--grid {item!r}: repeated value")
        for v in parsed:
            try:
                reading(base, key).replace(**{key: v})  # whether a group reads it is expand's to check
            except ValueError as e:
                raise ValueError(f"--grid {key}={v!r}: {e}") from None
        grid[key] = parsed
    return grid


@dataclass(frozen=True)
class Group:
    """One compiled program: a static config and its traced settings (each run seeds x settings)."""

    index: int
    config: Config
    static: dict
    settings: tuple[dict, ...]


def runs_of(group: Group, seeds: int) -> tuple[np.ndarray, object]:
    """The keys and traced hyperparameters of a group's runs, setting by setting, seeds
    ``0..seeds-1`` under each (run ``i``: setting ``i // seeds``, seed ``i % seeds``)."""
    keys = np.stack([np.asarray(jax.random.PRNGKey(s)) for _ in group.settings for s in range(seeds)])
    return keys, hyper_of(group.config, [s for s in group.settings for _ in range(seeds)])


def expand(grid: dict[str, list], base: Config) -> list[Group]:
    """Static combinations outermost (one group each), traced combinations within a group."""
    static_keys = [k for k in grid if k not in TRACED]
    traced_keys = [k for k in grid if k in TRACED]
    settings = tuple(dict(zip(traced_keys, v)) for v in itertools.product(*(grid[k] for k in traced_keys)))
    groups = []
    for i, values in enumerate(itertools.product(*(grid[k] for k in static_keys))):
        static = dict(zip(static_keys, values))
        try:
            config = base.replace(**static)
        except ValueError as e:  # a combination of individually valid values (batch > buffer)
            raise ValueError(f"--grid combination {static}: {e}") from None
        for s in settings:
            try:
                config.replace(**s)
            except ValueError as e:
                raise ValueError(f"--grid combination {static | s}: {e}") from None
        check_read(config, dict.fromkeys(grid, "--grid"))  # a field this group's runs do not read, whatever its values
        groups.append(Group(i, config, static, settings))
    return groups
