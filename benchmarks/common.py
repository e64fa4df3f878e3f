"""Shared by the benchmark scripts: machine description, timing, results files."""
from __future__ import annotations

import argparse
import json
import statistics
import time
from pathlib import Path

import jax

from benchmarks import host
from jaxddpg import cholesky
from jaxddpg.artifacts import atomic_write

RESULTS = Path(__file__).resolve().parent / "results"


def count(text: str, low: int = 1) -> int:
    """argparse type for a count: an integer >= ``low`` (1), or a clear error naming the value."""
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not an integer") from None
    if value < low:
        raise argparse.ArgumentTypeError(f"{value} must be >= {low}")
    return value


def seed_number(text: str) -> int:
    """argparse type for a seed number: an integer >= 0."""
    return count(text, 0)


def machine() -> dict:
    """The machine (``benchmarks.host.describe``) and JAX's side of it, with the Cholesky
    lowering (``jaxddpg.cholesky``: "xla" or jaxlib's "lapack"), which moves a Brax env's numbers."""
    here = host.describe()
    return {**{k: here[k] for k in ("cpu", "isa", "cores")}, "jax": jax.__version__, "backend": jax.default_backend(),
            "devices": len(jax.devices()), "cholesky": "xla" if cholesky.inlined() else "lapack",
            **{k: here[k] for k in ("python", "date")}}


def median_time(fn, repeats: int) -> tuple[float, list[float]]:
    """Median wall seconds of ``fn()`` (which must block until its result is ready)."""
    times = []
    for _ in range(repeats):
        start = time.perf_counter()
        fn()
        times.append(time.perf_counter() - start)
    return statistics.median(times), times


def read(name: str) -> dict | None:
    """benchmarks/results/<name>.json as it stands, or None where there is none yet."""
    path = RESULTS / f"{name}.json"
    return json.loads(path.read_text()) if path.exists() else None


def write(name: str, payload: dict) -> Path:
    RESULTS.mkdir(parents=True, exist_ok=True)
    path = RESULTS / f"{name}.json"
    atomic_write(path, json.dumps({"machine": machine(), **payload}, indent=2) + "\n")
    return path


def table(headers: list[str], rows: list[list]) -> str:
    cells = [headers] + [[f"{c:,.0f}" if isinstance(c, float) and abs(c) >= 100 else str(c) for c in r] for r in rows]
    widths = [max(len(r[i]) for r in cells) for i in range(len(headers))]
    fmt = lambda r: "| " + " | ".join(c.rjust(w) for c, w in zip(r, widths)) + " |"
    return "\n".join([fmt(cells[0]), "|" + "|".join("-" * (w + 2) for w in widths) + "|"] + [fmt(r) for r in cells[1:]])


def iqm_text(iq: dict, digits: int) -> str:
    """An ``iqm_interval`` record as "IQM [low, high]" at ``digits`` decimals ("-" where none,
    as for the bounds of one run)."""
    f = lambda v: "-" if v is None else f"{v:.{digits}f}"
    return "-" if iq["value"] is None else f"{f(iq['value'])} [{f(iq['low'])}, {f(iq['high'])}]"


def final_actors(c, carry, seeds: int) -> list:
    """The actor variables of each of ``seeds`` runs of ``c`` (agent states in ``carry``, leading runs axis)."""
    from jaxddpg.loop import build

    agent = build(c).agent
    return [agent.export(jax.tree.map(lambda x: x[i], carry.agent))["actor"] for i in range(seeds)]


def final_greedy_scores(c, carry, seeds: int, games: int) -> list:
    """Each of ``seeds`` runs' final greedy policy (``final_actors``) over ``games`` episodes of
    ``c``'s env, each from its own reset, against the game's built-in policy where it has one:
    one (games,) array of scores per seed, the same resets for every policy."""
    import numpy as np

    from jaxddpg import greedy
    from jaxddpg.loop import build, greedy_start

    env, task, _, agent = build(c)
    play = jax.jit(lambda actor, keys: greedy.play(env, task, lambda obs: agent.policy(actor, obs), keys, greedy_start(c, env))[0])
    keys = jax.random.split(jax.random.PRNGKey(10_000), games)
    return [np.asarray(play(actor, keys)) for actor in final_actors(c, carry, seeds)]


def run_points(c, seeds: list[int], points: list[dict], stop_when_solved: bool) -> tuple[list[dict], list[list[float]], float]:
    """Run i trains ``c`` with ``points[i]``'s traced values from ``PRNGKey(seeds[i])``, all as
    one run set: each run's ``episodes.summarise`` record and greedy scores, and the set's seconds."""
    import numpy as np

    from jaxddpg import space
    from jaxddpg.loop import task_of
    from jaxddpg.runner import run

    keys = np.stack([np.asarray(jax.random.PRNGKey(s)) for s in seeds])
    start = time.perf_counter()
    result = run(c, keys, space.hyper_of(c, points), stop_when_solved=stop_when_solved, progress=False)
    seconds = time.perf_counter() - start
    task = task_of(c)
    return ([result.summary_of(i, task)[0] for i in range(len(seeds))], [result.greedy_score[i].tolist() for i in range(len(seeds))],
            seconds)
