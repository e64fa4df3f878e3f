"""Search spaces over the traced Config fields: the range and scale a search draws each from.

A traced field declares its range on the field (``config.traced(default, (low, high,
"log"))``); ``--space name`` takes it, ``--space name=low:high[:log]`` gives another. Only
traced fields can be searched: every value of them shares one compiled program, so a batch of
trials (or a population) is one program. A static field is fixed for the whole search.
"""
from __future__ import annotations

import dataclasses
import math
import typing
from dataclasses import dataclass

import jax
import numpy as np

from jaxddpg import artifacts
from jaxddpg.config import Config, traced_fields, unread

_FIELDS = {f.name: f for f in dataclasses.fields(Config)}
_TYPES = typing.get_type_hints(Config)


@dataclass(frozen=True)
class Dimension:
    """One searched field: values in [low, high], drawn uniformly on a log scale where ``log``;
    ``integer`` for the fields counted in env steps."""

    low: float
    high: float
    log: bool
    integer: bool = False

    def clip(self, value: float) -> float:
        value = min(max(value, self.low), self.high)
        return float(round(value)) if self.integer else float(value)

    def text(self) -> str:
        return f"{self.low:g}:{self.high:g}{':log' if self.log else ''}"


def declared(name: str) -> Dimension | None:
    """The range field ``name`` declares (None: it declares none)."""
    space = _FIELDS[name].metadata.get("space")
    return None if space is None else Dimension(space[0], space[1], space[2] == "log", _TYPES[name] is int)


def parse(items: typing.Sequence[str], config: Config, flag: str = "--space") -> dict[str, Dimension]:
    """``["lr_actor", "tau=1e-3:0.1:log"]`` -> {name: Dimension}, each checked against ``config``
    (a field its runs read, a range it accepts at both ends). No items: every declared field
    that a run of ``config`` reads."""
    if not items:
        return {n: declared(n) for n in traced_fields(config.algorithm) if declared(n) and unread(config, n) is None}
    out: dict[str, Dimension] = {}
    for item in items:
        name, sep, text = item.partition("=")
        name = name.strip().replace("-", "_")
        if name not in _FIELDS:
            raise ValueError(f"{flag} {item!r}: unknown config field {name!r}")
        if name not in traced_fields():
            raise ValueError(f"{flag} {name}: a static field (it changes shapes or the program), fixed for the whole "
                             f"search; set it with --grid {name}=VALUE")
        if name in out:
            raise ValueError(f"{flag} {name} given twice")
        why = unread(config, name)
        if why is not None:
            raise ValueError(f"{flag} {name}: {why}")
        dim = _read(flag, name, text) if sep else declared(name)
        if dim is None:
            raise ValueError(f"{flag} {name}: declares no range; give one as {name}=LOW:HIGH or {name}=LOW:HIGH:log")
        for end in (dim.low, dim.high):
            try:
                config.replace(**{name: int(end) if dim.integer else end})
            except ValueError as e:
                raise ValueError(f"{flag} {name}={dim.text()}: {e}") from None
        out[name] = dim
    return out


def _read(flag: str, name: str, text: str) -> Dimension:
    parts = text.split(":")
    if len(parts) not in (2, 3) or (len(parts) == 3 and parts[2] not in ("log", "linear")):
        raise ValueError(f"{flag} {name}={text}: expected LOW:HIGH or LOW:HIGH:log")
    try:
        low, high = float(parts[0]), float(parts[1])
    except ValueError:
        raise ValueError(f"{flag} {name}={text}: LOW and HIGH must be numbers") from None
    log = len(parts) == 3 and parts[2] == "log"
    if not (math.isfinite(low) and math.isfinite(high) and low < high):
        raise ValueError(f"{flag} {name}={text}: needs finite LOW < HIGH")
    if log and low <= 0:
        raise ValueError(f"{flag} {name}={text}: a log scale needs LOW > 0")
    integer = _TYPES[name] is int
    if integer and (low != int(low) or high != int(high)):
        raise ValueError(f"{flag} {name}={text}: {name} counts env steps; LOW and HIGH must be whole")
    return Dimension(low, high, log, integer)


def hyper_of(config: Config, values: typing.Sequence[dict]):
    """The traced values of runs: ``config.hyper()`` with each run's ``values`` (field ->
    value) in place, as a record of (runs,) float32 arrays (of length 0 for no runs)."""
    base = config.hyper()
    if not values:
        return jax.tree.map(lambda x: np.zeros(0, np.float32), base)
    rows = [base._replace(**{k: np.float32(v) for k, v in vs.items()}) for vs in values]
    return jax.tree.map(lambda *xs: np.asarray(xs, np.float32), *rows)


def spec(kind: str, search) -> dict:
    """What a resumed search must match: its kind, and every field of ``search`` (a dataclass
    with ``config`` and ``space``, as ``optuna_search.Study`` and ``pbt.Population`` are)."""
    return {"search": kind, "base": artifacts.config_dict(search.config),
            "space": {k: dataclasses.asdict(v) for k, v in search.space.items()},
            **{f.name: getattr(search, f.name) for f in dataclasses.fields(search) if f.name not in ("config", "space")}}
