"""The algorithm x replay study's table: solve rate, Kaplan-Meier median episodes to solve,
IQM of the final 100-episode average, and seconds to solve for one run alone, with the
published medians beside it.

It reads the runs of ``python -m jaxddpg.sweep --preset study`` (``--study``, default
benchmarks/results/study; finished groups are read from its groups/ folder, so a study still
running gives the rows of the settings done so far). The sweep's own seconds are those of 8
runs sharing a core, so seconds to solve come from a separate, quiet measurement: each
setting trains one run of its config alone on one core (seed 0, --rate-steps env steps in
chunks of 5,000, compile excluded), its env steps/s over the chunks after the first is taken
as the run's rate throughout, and each run of the study is put at ``solve_step / rate``
seconds, censored at ``env_steps / rate`` when unsolved; the Kaplan-Meier median of those is
the column. Writes benchmarks/results/study.json (``--name``: another file, for another sweep).

    python -m benchmarks.study [--study benchmarks/results/study] [--rate-steps 20000] [--rates study.json]
                               [--name study]
"""
from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

from jaxddpg import compile_cache
from jaxddpg.devices import set_up_process

set_up_process()
compile_cache.enable()

import jax  # noqa: E402
import jax.numpy as jnp  # noqa: E402
import numpy as np  # noqa: E402

from benchmarks.algorithms import published  # noqa: E402
from benchmarks.common import RESULTS, count, table, write  # noqa: E402
from jaxddpg import Config  # noqa: E402
from jaxddpg.artifacts import config_from_dict  # noqa: E402
from jaxddpg.loop import make_chunks  # noqa: E402
from jaxddpg.report import aggregate, survival_of  # noqa: E402

CHUNK = 5_000


def study_rows(folder: Path) -> list[dict]:
    """Every finished run's summary row, from the sweep's groups/g*.npz, in group order."""
    files = sorted((folder / "groups").glob("g*[0-9].npz"), key=lambda p: int(p.stem[1:]))
    if not files:
        raise FileNotFoundError(f"{folder}/groups holds no finished group: run python -m jaxddpg.sweep --preset study "
                                f"--out {folder} first")
    rows = []
    for f in files:
        with np.load(f, allow_pickle=False) as z:
            rows += json.loads(z["rows"].tobytes().decode())["rows"]
    return rows


def lone_rate(config: Config, steps: int) -> float:
    """Env steps/s of one run of ``config`` alone on one device, over its chunks after the
    first (the first includes the warm-up before learning starts)."""
    chunks = make_chunks(config)
    # the runner's guarded step; the budget (prioritised replay's beta horizon) is the config's
    step = jax.jit(lambda carry: chunks.run(carry, None, CHUNK, stop_when_solved=jnp.bool_(False))[0], donate_argnums=0)
    carry = jax.block_until_ready(step(jax.jit(chunks.init)(jax.random.PRNGKey(0))))
    timed = steps // CHUNK - 1
    start = time.perf_counter()
    for _ in range(timed):
        carry = step(carry)
    jax.block_until_ready(carry)
    return timed * CHUNK / (time.perf_counter() - start)


def interval(row: dict, name: str, fmt: str) -> str:
    """``row[name]`` with its 95% interval, "value [low, high]"; "-" where it does not exist."""
    shown = lambda v: "-" if v is None else fmt.format(v)
    return "-" if row[name] is None else f"{shown(row[name])} [{shown(row[name + '_low'])}, {shown(row[name + '_high'])}]"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--study", type=Path, default=RESULTS / "study")
    parser.add_argument("--rate-steps", type=count, default=20_000)
    parser.add_argument("--name", default="study", help="the results file: benchmarks/results/NAME.json")
    parser.add_argument("--rates", type=Path, help="take each setting's lone-run env steps/s from this earlier "
                        "benchmarks/results/study.json instead of timing them again (to refresh the table as groups finish)")
    args = parser.parse_args()
    if args.rate_steps < 2 * CHUNK:
        parser.error(f"--rate-steps must be at least {2 * CHUNK} (one chunk to warm up, one timed), got {args.rate_steps}")
    spec = json.loads((args.study / "sweep.json").read_text())
    base = config_from_dict(spec["base"])
    # a sweep of some algorithms over one replay (--grid algorithm=...) names no replay: its base's
    rows = [{"algorithm": base.algorithm, "replay": base.replay} | r for r in study_rows(args.study)]
    grid = spec["grid"]
    settings = [(a, r) for a in grid.get("algorithm", [base.algorithm]) for r in grid.get("replay", [base.replay])]
    earlier, rate_steps, rates_timed = {}, args.rate_steps, None  # None: timed in this run
    if args.rates:
        before = json.loads(args.rates.read_text())
        earlier = {(s["algorithm"], s["replay"]): s["lone_env_steps_per_second"] for s in before["settings"]}
        rate_steps, rates_timed = before["rate_steps"], before.get("rates_timed") or before["machine"]["date"]
        if missing := [s for s in settings if s not in earlier]:
            parser.error(f"--rates {args.rates} has no rate for {missing}")
    results, cells = [], []
    for algorithm, replay in settings:
        rate = earlier.get((algorithm, replay)) or lone_rate(base.replace(algorithm=algorithm, replay=replay), args.rate_steps)
        runs = [r for r in rows if (r["algorithm"], r["replay"]) == (algorithm, replay)]
        if not runs:  # its group has not finished
            results.append({"algorithm": algorithm, "replay": replay, "runs": 0, "lone_env_steps_per_second": rate})
            cells.append([algorithm, replay, "not run yet", "-", "-", "-", f"{rate:,.0f}", "-"])
            continue
        agg = aggregate(runs, ["algorithm", "replay"])[0]
        alone = [r | {"seconds_to_solve": None if r["solve_step"] is None else r["solve_step"] / rate,
                      "wall_seconds": r["env_steps"] / rate} for r in runs]
        km = survival_of(alone, "seconds")
        results.append({**agg, "lone_env_steps_per_second": rate, "km_median_seconds_alone": km.median,
                        "km_median_seconds_alone_low": km.median_low, "km_median_seconds_alone_high": km.median_high})
        cells.append([algorithm, replay, f"{agg['solved']}/{agg['runs']}", interval(agg, "km_median_episodes", "{:.0f}"),
                      interval(agg, "iqm_final_avg100", "{:.2f}"), interval(results[-1], "km_median_seconds_alone", "{:.0f}"),
                      f"{rate:,.0f}", published(algorithm) if replay == "uniform" else "-"])
        print(cells[-1], flush=True)
    write(args.name, {"study": str(args.study), "rate_steps": rate_steps, "rates_timed": rates_timed,
                    "settings": results})
    print(table(["algorithm", "replay", "solved", "KM median episodes [95%]", "IQM final avg100 [95%]",
                 "s to solve, one run alone [95%]", "lone env steps/s", "published median episodes"], cells))


if __name__ == "__main__":
    main()
