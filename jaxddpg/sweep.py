"""``python -m jaxddpg.sweep``: a grid of settings x seeds as vmapped runs, sharded over devices.

Traced settings (learning rates, tau, gamma, noise, weight decay, clip) share one compiled
program; each static setting (algorithm, env, hidden widths, batch, buffer, envs, norm)
compiles once and runs after the previous one. Each run is an independent training with its own seed: nothing is
averaged across runs. Run seed ``s`` uses ``PRNGKey(s)`` under every setting, so settings are
compared on the same seeds.

Writes into ``--out``: sweep.json (what was asked), summary.csv (one row per run),
aggregate.csv (one row per setting: Kaplan-Meier medians and interquartile means with 95%
intervals, ``jaxddpg.stats``), scores.npz, curves.png, solve.png, survival.png (share solved
by episode, one Kaplan-Meier curve per setting), and with a single swept field
``solve_vs_<field>.png``. Interrupted, the same command resumes where it stopped:
finished groups are kept, the running group continues from its last checkpoint.
"""
from __future__ import annotations

import importlib.util
import json
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Literal

import jax
import numpy as np
import tyro
from jax.experimental import multihost_utils

from jaxddpg import artifacts, compile_cache, report, tracking
from jaxddpg import checkpoint as ckpt
from jaxddpg.agents import AGENTS
from jaxddpg.config import DDPG_0_1, FAST, WRITEUP_HYPERPARAMETERS, Config, check_count, check_read, check_seconds
from jaxddpg.devices import set_up_process, use_cpu_lowerings
from jaxddpg.loop import task_of
from jaxddpg.grid import Group, expand, grid_key, parse_grid, runs_of
from jaxddpg.runner import check_memory, run

SPEC = "sweep.json"


@dataclass(frozen=True)
class Preset:
    """A named sweep: config changes from the defaults, a grid, seeds and a budget, and
    whether its runs stop once solved (as if --stop-when-solved were given)."""

    about: str
    seeds: int
    total_steps: int
    base: dict = field(default_factory=dict)
    grid: tuple[str, ...] = ()
    stop_when_solved: bool = False


PRESETS = {
    "quick": Preset("the main job: the fast preset (jaxddpg.config.FAST) on 4 seeds, each stopping once solved, at most "
                    "60k vector steps", 4, 60_000, base=FAST, stop_when_solved=True),
    "writeup-figure2": Preset("the write-up's hyperparameters on 8 seeds (its Figure 2, with spread)", 8, 100_000,
                              base=WRITEUP_HYPERPARAMETERS),
    "writeup-figure1": Preset("episodes and time to solve against hidden width (the write-up's Figure 1, with error bars)",
                              4, 100_000, grid=("hidden=16x16,32x32,64x64,128x128,256x256",)),
    "fast": Preset("the fast preset (jaxddpg.config.FAST: many envs per seed) on 8 seeds, each stopping once solved",
                   8, 60_000, base=FAST, stop_when_solved=True),
    "ddpg-0.1": Preset("shared DDPG's defaults up to 0.1 (jaxddpg.config.DDPG_0_1) on 32 seeds, each stopping once "
                       "solved, at most 150k env steps (docs/results.md, the 32-seed table)", 32, 150_000,
                       base=DDPG_0_1, stop_when_solved=True),
    "algorithms": Preset("every algorithm on 8 seeds with one budget (docs/results.md, the comparison)", 8, 100_000,
                         grid=("algorithm=" + ",".join(AGENTS),)),
    "study": Preset("algorithm x replay (uniform, prioritized) on 16 seeds, each the full 100k env steps (the README's "
                    "controlled comparison; resumable, several hours on 2 cores)", 16, 100_000,
                    grid=("algorithm=" + ",".join(AGENTS), "replay=uniform,prioritized")),
}


@dataclass(frozen=True)
class Args:
    """Sweep a grid of settings (algorithms, envs, hyperparameters) x seeds."""

    preset: Literal["quick", "fast", "writeup-figure2", "writeup-figure1", "ddpg-0.1", "algorithms", "study"] | None = None
    """A named sweep (its grid, seeds and budget; --grid, --seeds and --total-steps override)."""
    grid: tyro.conf.UseAppendAction[tuple[str, ...]] = ()
    """key=v1,v2,... over any config field (repeatable); hidden widths as 64x64."""
    seeds: int | None = None
    """Runs per setting (default 4, or the preset's)."""
    total_steps: int | None = None
    """Env-step budget per run (default: the preset's, else the config default)."""
    out: Path | None = None
    """Output folder (default runs/sweep-<preset or grid>-<time>). Re-running into it resumes."""
    stop_when_solved: bool = False
    """Stop each run right after the env step in which it solved, and a group once all have
    (default: every run uses its full budget, so the post-solve stability is measured)."""
    checkpoint_every: int = 1
    """Save the running group's full state every this many chunks."""
    checkpoint_seconds: float = 60.0
    """Save no sooner than this many seconds after the last save (0: after every
    --checkpoint-every chunks), and at the end. A save copies and writes the whole state,
    replay buffer included; with --preset fast's 1,000-step chunks, saving after each one
    doubled a run's time. A killed run resumes from its last save; Ctrl-C between chunks
    saves first."""
    force: bool = False
    """Start afresh in an --out folder that holds another sweep's files."""
    progress: bool = True
    compile_cache: bool = True
    """Keep compiled programs in a disk cache (``$JAXDDPG_CACHE_DIR``, default
    ~/.cache/jaxddpg/xla), so running the same config again skips compiling."""
    track: Literal["tensorboard", "wandb"] | None = None
    """Log every chunk's scalars of every run to TensorBoard (under --out/tensorboard) or W&B
    (offline unless WANDB_MODE says otherwise), tagged by setting and seed."""
    search: Literal["grid", "optuna", "pbt"] = "grid"
    """grid: every combination of --grid x --seeds; optuna: an Optuna study of --trials trials
    over --space, --batch of them training at once as one compiled program
    (``jaxddpg.optuna_search``); pbt: population-based training of --population members over
    --space in the compiled loop (``jaxddpg.pbt``). With optuna and pbt, --grid fixes the
    other fields, one value each."""
    trials: int | None = None
    """--search optuna: trials in the study (default 32); trial n trains on seed n."""
    batch: int | None = None
    """--search optuna: trials training at once (default 8); a finished or pruned one's place
    goes to the next trial."""
    space: tyro.conf.UseAppendAction[tuple[str, ...]] = ()
    """--search optuna or pbt: a searched traced field, as its name (its declared range) or
    name=LOW:HIGH[:log] (repeatable; default: every field with a declared range the runs read)."""
    objective: Literal["solve", "greedy"] | None = None
    """--search optuna: solve (default; the env step of solving, unsolved trials censored at
    the budget) or greedy (the final greedy score)."""
    sampler: Literal["tpe", "random"] | None = None
    """--search optuna: Optuna's TPE (default) or random sampler."""
    pruner: Literal["median", "none"] | None = None
    """--search optuna: median (default; Optuna's MedianPruner at every chunk) or none."""
    compute: int | None = None
    """--search optuna: env steps the trials may spend together; then the running ones stop
    (told as pruned) and no new one starts (default: no cap)."""
    population: int | None = None
    """--search pbt: members (default 8); member m trains on seed m."""
    pbt_every: int | None = None
    """--search pbt: env steps between PBT steps, a multiple of chunk_steps (default 10000)."""
    pbt_fitness: Literal["avg100", "greedy"] | None = None
    """--search pbt: what ranks the members: their 100-episode average (default) or greedy score."""
    pbt_replay: Literal["own", "donor"] | None = None
    """--search pbt: a member that takes a donor's agent keeps its own replay (default) or copies the donor's."""
    pbt_init: Literal["prior", "config"] | None = None
    """--search pbt: members start from values drawn from the --space ranges (default) or
    from the config's values (member 0 as they are, the others explored once)."""
    coordinator: str | None = None
    """host:port of process 0, to run one sweep over several hosts (jax.distributed)."""
    num_processes: int = 1
    process_id: int = 0


def check_args(args: Args) -> None:
    """Every count on the command line, checked before anything starts: None is "not given",
    0 and negative values are refused with the flag named."""
    for flag, value, low in (("--seeds", args.seeds, 1), ("--total-steps", args.total_steps, 1),
                             ("--checkpoint-every", args.checkpoint_every, 1), ("--num-processes", args.num_processes, 1),
                             ("--process-id", args.process_id, 0)):
        if value is not None:
            check_count(flag, value, low)
    check_seconds("--checkpoint-seconds", args.checkpoint_seconds)
    if args.process_id >= args.num_processes:
        raise ValueError(f"--process-id={args.process_id}: must be below --num-processes={args.num_processes}")
    for flag, value in (("--trials", args.trials), ("--batch", args.batch), ("--compute", args.compute)):
        if value is not None:
            check_count(flag, value)
    for flag, value in (("--population", args.population), ("--pbt-every", args.pbt_every)):
        if value is not None:
            check_count(flag, value, 2 if flag == "--population" else 1)
    flags = {"optuna": {"--trials": args.trials, "--batch": args.batch, "--objective": args.objective,
                        "--sampler": args.sampler, "--pruner": args.pruner, "--compute": args.compute},
             "pbt": {"--population": args.population, "--pbt-every": args.pbt_every, "--pbt-fitness": args.pbt_fitness,
                     "--pbt-replay": args.pbt_replay, "--pbt-init": args.pbt_init},
             "grid": {"--seeds": args.seeds, "--stop-when-solved": args.stop_when_solved or None, "--track": args.track,
                      "--coordinator": args.coordinator},
             "search": {"--space": args.space or None}}
    applies = {args.search, "search"} if args.search != "grid" else {"grid"}
    for flag, value in ((f, v) for name in flags if name not in applies for f, v in flags[name].items()):
        if value is not None:
            raise ValueError(f"{flag} does not apply to --search {args.search}"
                             + (" (each trial or member trains on its own seed, its number)" if flag == "--seeds" else ""))


def _spec(args: Args) -> dict:
    """The whole request, resolved: what a resumed sweep must match."""
    preset = PRESETS[args.preset] if args.preset else None
    base = Config().replace(**(preset.base if preset else {}))
    check_read(base, dict.fromkeys(preset.base if preset else (), f"--preset {args.preset}"))
    steps = args.total_steps if args.total_steps is not None else (preset.total_steps if preset else base.total_steps)
    base = base.replace(total_steps=steps)
    parse_grid(args.grid, base)  # refuses a key given twice on the command line, before the preset's merge
    # a --grid key replaces the preset's values for that key
    by_key = {grid_key(item): item for item in list(preset.grid if preset else ()) + list(args.grid)}
    grid = parse_grid(list(by_key.values()), base)
    seeds = args.seeds if args.seeds is not None else (preset.seeds if preset else 4)
    return {"preset": args.preset, "base": artifacts.config_dict(base, set_only=True), "grid": {k: [list(v) if isinstance(v, tuple) else v for v in vs] for k, vs in grid.items()},
            "seeds": seeds, "stop_when_solved": args.stop_when_solved or bool(preset and preset.stop_when_solved)}


def _groups(spec: dict) -> list[Group]:
    base = artifacts.config_from_dict(spec["base"])
    grid = {k: [tuple(v) if isinstance(v, list) else v for v in vs] for k, vs in spec["grid"].items()}
    return expand(grid, base)


def _run_group(g: Group, spec: dict, out: Path, args: Args, tracker=None) -> dict:
    """Trains one group (or resumes it) and returns its per-run results (saved to groups/)."""
    seeds = spec["seeds"]
    done_file = out / "groups" / f"g{g.index}.npz"
    done_file.parent.mkdir(exist_ok=True)
    if _from_process_0(int(done_file.exists())):
        if not done_file.exists():
            raise FileNotFoundError(f"{done_file}: process 0 has it but this process does not; resuming a sweep "
                                    "over several hosts needs --out on a filesystem they share")
        with np.load(done_file, allow_pickle=False) as z:
            return json.loads(z["rows"].tobytes().decode()) | {"scores": [z[f"scores{i}"] for i in range(int(z["runs"]))]}
    keys, hyper = runs_of(g, seeds)
    label = ", ".join(f"{k}={v}" for k, v in rows_format(g.static).items()) or "default"
    print(f"group {g.index + 1}: {label}: {len(g.settings)} setting(s) x {seeds} seeds = {len(keys)} runs")
    names = [", ".join(f"{k}={v}" for k, v in rows_format(g.static | s).items()) or "default" for s in g.settings]
    on_chunk = tracker.runs([f"{n}/seed{i}" for n in names for i in range(seeds)]) if tracker else None
    result = run(g.config, keys, hyper, stop_when_solved=spec["stop_when_solved"], progress=args.progress,
                 checkpoint=out / "groups" / f"g{g.index}.ckpt.npz", checkpoint_every=args.checkpoint_every,
                 checkpoint_seconds=args.checkpoint_seconds, resume=True,
                 on_chunk=on_chunk)
    rows, scores = [], []
    task = task_of(g.config)
    diverged = result.diverged_step
    for i in range(len(keys)):
        setting = g.settings[i // seeds]
        # seconds_to_solve: the group's wall-clock when this run solved (its runs share the machine)
        summary, s, _ = result.summary_of(i, task)
        rows.append({**rows_format(g.static | setting), "seed": i % seeds, **summary,
                     "diverged_step": int(diverged[i]) if diverged[i] >= 0 else None})
        scores.append(s.astype(np.float32))
    if jax.process_index() == 0:
        buf = _npz(rows=np.frombuffer(json.dumps({"rows": rows}).encode(), np.uint8), runs=np.int64(len(rows)),
                   **{f"scores{i}": s for i, s in enumerate(scores)})
        artifacts.atomic_write(done_file, buf)
        for p in (out / "groups" / f"g{g.index}.ckpt.npz", ckpt.previous(out / "groups" / f"g{g.index}.ckpt.npz")):
            p.unlink(missing_ok=True)
    return {"rows": rows, "scores": scores}


def rows_format(values: dict) -> dict:
    """Grid values as they appear in tables: hidden widths as 64x64."""
    return {k: "x".join(map(str, v)) if isinstance(v, tuple) else v for k, v in values.items()}


def _npz(**arrays) -> bytes:
    import io

    buf = io.BytesIO()
    np.savez(buf, **arrays)
    return buf.getvalue()


def prepare(out: Path, spec: dict, force: bool):
    """Creates and locks ``out``; (True when it resumes the same sweep, the held lock or
    None). Another sweep's folder needs --force, and one another process holds is refused.

    Process 0 decides (and writes); the others follow its decision, so hosts cannot disagree."""
    status, error, held = 0, "", None
    if jax.process_index() == 0:
        try:
            resumed, held = _prepare_here(out, spec, force)
            status = 1 if resumed else 0
        except FileExistsError as e:
            status, error = 2, str(e)
    status = _from_process_0(status)
    if status == 2:
        raise FileExistsError(error or f"process 0 refused --out {out}; see its error")
    return status == 1, held


def _from_process_0(value: int) -> int:
    if jax.process_count() == 1:
        return value
    return int(multihost_utils.broadcast_one_to_all(np.int32(value)))


def _prepare_here(out: Path, spec: dict, force: bool):
    same = (out / SPEC).is_file() and not force
    if same and artifacts.read_json(out / SPEC) != spec:
        raise FileExistsError(f"--out {out} holds a different sweep ({SPEC} differs); choose another folder or pass --force")
    if not same and artifacts.holds_files(out) and not force:
        raise FileExistsError(f"--out {out} already holds files that are not a sweep; choose another folder or pass --force")
    held = artifacts.lock(artifacts.make_out(out))
    if same:
        return True, held
    if force:
        for p in (out / "groups").glob("g*.npz") if (out / "groups").exists() else ():
            p.unlink()
        for name in ("study.db", "pbt.ckpt.npz", "pbt.ckpt.prev.npz", "lineage.csv"):  # a search's state
            (out / name).unlink(missing_ok=True)
    artifacts.atomic_write(out / SPEC, json.dumps(spec, indent=2))
    return False, held


def _search_config(args: Args) -> Config:
    """The one config an Optuna study or a PBT population trains: the defaults, the preset's
    and --total-steps, and --grid's single values."""
    grid = _spec(args)
    several = [k for k, values in grid["grid"].items() if len(values) > 1]
    if several:
        raise ValueError(f"--search {args.search}: --grid {several[0]} has several values; a search fixes the other fields "
                         "(one --grid value each) and searches traced ones given with --space")
    (group,) = _groups(grid)
    return group.config


def _population(args: Args) -> list[dict]:
    """``--search pbt``: the population ``args`` describes, trained or resumed; its members' rows."""
    from jaxddpg import pbt, space

    config = _search_config(args)
    pop = pbt.Population(config, space.parse(args.space, config), args.population or 8, args.pbt_every or 10_000,
                         args.pbt_fitness or "avg100", args.pbt_replay or "own", init=args.pbt_init or "prior")
    out = Path(args.out or Path("runs") / f"search-pbt-{time.strftime('%Y%m%d-%H%M%S')}")
    resumed, _held = prepare(out, pop.spec(), args.force)
    print(f"jaxddpg.sweep --search pbt{' (resumed)' if resumed else ''}: {pop.size} members, a PBT step every "
          f"{pop.every:,} env steps, {config.total_steps:,} env steps each, over "
          f"{', '.join(f'{k} {d.text()}' for k, d in pop.space.items())} -> {out}")
    rows = pbt.train(pop, out, args.progress, args.checkpoint_seconds).members
    print(report.text_table(rows, ["member", *pop.space, "final_avg100", "max_avg100", "solved_episode", "final_greedy_score"]))
    print(f"wrote {out} (lineage.csv, lineage.png, fitness.png, summary.csv)")
    return rows


def _study(args: Args) -> list[dict]:
    """``--search optuna``: the study ``args`` describes, run or resumed; its trials' rows."""
    try:
        from jaxddpg import optuna_search
    except ImportError:
        raise ImportError("--search optuna needs Optuna: pip install 'jaxddpg[search]'") from None
    from jaxddpg import space

    config = _search_config(args)
    study = optuna_search.Study(config, space.parse(args.space, config), args.trials or 32, args.batch or 8,
                                args.objective or "solve", args.sampler or "tpe", args.pruner or "median", compute=args.compute)
    out = Path(args.out or Path("runs") / f"search-optuna-{time.strftime('%Y%m%d-%H%M%S')}")
    resumed, _held = prepare(out, study.spec(), args.force)
    print(f"jaxddpg.sweep --search optuna{' (resumed)' if resumed else ''}: {study.trials} trials, {study.batch} at a time, "
          f"{study.config.total_steps:,} env steps each, over {', '.join(f'{k} {d.text()}' for k, d in study.space.items())} -> {out}")
    s = optuna_search.search(study, out, args.progress)
    rows = optuna_search.trial_rows(s)
    done = sorted((r for r in rows if r["state"] == "complete"), key=lambda r: r["value"], reverse=study.objective == "greedy")
    print(report.text_table(done[:5], ["trial", "value", *study.space, "solve_step", "max_avg100", "final_greedy_score"]))
    print(f"best of {len(done)} complete trials ({sum(r['state'] == 'pruned' for r in rows)} pruned) above; wrote {out} "
          f"(optuna-dashboard sqlite:///{out / optuna_search.STORAGE})")
    return rows


def sweep(args: Args) -> list[dict]:
    """Runs (or resumes) the sweep ``args`` describes; returns the aggregate table (with
    --search optuna, the study's trials; with pbt, the members)."""
    check_args(args)
    if args.search != "grid":
        return _study(args) if args.search == "optuna" else _population(args)
    spec = _spec(args)
    groups = _groups(spec)
    for g in groups:  # all of them before the first one allocates anything
        check_memory(g.config, spec["seeds"] * len(g.settings))
    name = args.preset or ("-".join(spec["grid"]) or "default")
    out = args.out or Path("runs") / f"sweep-{name}-{time.strftime('%Y%m%d-%H%M%S')}"
    resumed, _held = prepare(Path(out), spec, args.force)
    runs = sum(len(g.settings) for g in groups) * spec["seeds"]
    print(f"jaxddpg.sweep{' (resumed)' if resumed else ''}: {runs} runs in {len(groups)} compiled group(s), "
          f"{spec['base']['total_steps']:,} env steps each, on {jax.device_count()} {jax.devices()[0].platform} device(s) -> {out}")
    rows, scores = [], []
    tracker = tracking.make(args.track, Path(out), spec) if jax.process_index() == 0 else None
    try:
        for g in groups:
            r = _run_group(g, spec, Path(out), args, tracker)
            rows += r["rows"]
            scores += r["scores"]
    finally:
        if tracker is not None:
            tracker.close()
    swept = [k for k, values in spec["grid"].items() if len(values) > 1]  # single values just set the config
    table = report.aggregate(rows, swept)
    if jax.process_index() == 0:
        _write_outputs(Path(out), rows, scores, table, swept, args.preset)
    print(f"\n{runs} runs in {len(groups)} compiled group(s)")
    teams = [k for k in dict.fromkeys(k for r in table for k in r)  # a competitive task's sides, apart
             if k.startswith("iqm_final_avg100_") and not k.endswith(("_low", "_high"))]
    print(report.text_table(report.with_intervals(table), swept + [
        "runs", "solved", "km_median_episodes", "km_median_seconds", "iqm_final_avg100", "iqm_max_avg100", *teams, "diverged"]))
    print("Kaplan-Meier medians (unsolved runs censored at their last episode) and interquartile means, "
          "with 95% intervals in brackets")
    for r in rows:
        if r["diverged_step"] is not None:
            print(f"diverged: {', '.join(f'{k}={r[k]}' for k in swept)} seed {r['seed']} at env step {r['diverged_step']}")
    print(f"wrote {out}")
    return table


def _write_outputs(out: Path, rows, scores, table, swept, preset: str | None) -> None:
    report.write_csv(out / "summary.csv", rows)
    report.write_csv(out / "aggregate.csv", table)
    n = max((len(s) for s in scores), default=0)
    padded = np.full((len(scores), n), np.nan, np.float32)
    for i, s in enumerate(scores):
        padded[i, : len(s)] = s
    artifacts.atomic_write(out / "scores.npz", _npz(scores=padded, episodes=np.array([len(s) for s in scores]),
                                                      seed=np.array([r["seed"] for r in rows])))
    label = lambda r: ", ".join(f"{k}={r[k]}" for k in swept) or (preset or "default")
    labels = list(dict.fromkeys(label(r) for r in rows))
    by_label = {lb: [s for r, s in zip(rows, scores) if label(r) == lb] for lb in labels}
    solved = {lb: [r["solved_episode"] for r in rows if label(r) == lb] for lb in labels}
    report.plot_curves(out / "curves.png", labels, by_label)
    report.plot_solve_distribution(out / "solve.png", labels, solved)
    report.plot_survival(out / "survival.png", labels, {lb: [r for r in rows if label(r) == lb] for lb in labels})
    if len(swept) == 1:
        report.plot_against(out / f"solve_vs_{swept[0]}.png", swept[0], rows, table)


def main(argv: list[str] | None = None) -> list[dict]:
    """The command line, for a fresh process: it sets process-wide state (the device layout,
    the compile cache, the CPU lowerings) and leaves it set. From Python, call ``sweep``."""
    args = tyro.cli(Args, args=argv)
    try:
        check_args(args)
    except ValueError as e:
        print(f"error: {e}", file=sys.stderr)
        raise SystemExit(2)
    compile_cache.use(args.compile_cache)
    if args.search == "optuna" and importlib.util.find_spec("optuna"):
        import optuna  # the search prints a line per trial; Optuna's own INFO lines would repeat it

        optuna.logging.set_verbosity(optuna.logging.WARNING)
    if args.coordinator:
        jax.distributed.initialize(args.coordinator, args.num_processes, args.process_id)
        use_cpu_lowerings()
    else:
        set_up_process()
    try:
        return sweep(args)
    except (ValueError, FileExistsError, FileNotFoundError, MemoryError, ImportError, ckpt.CheckpointError,
            artifacts.WriteError) as e:
        print(f"error: {e}", file=sys.stderr)
        raise SystemExit(2)
    except KeyboardInterrupt:
        print("interrupted; run the same command again to resume", file=sys.stderr)
        raise SystemExit(130)


if __name__ == "__main__":
    main()
