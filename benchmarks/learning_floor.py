"""The learning test's floor over many seeds: how often each algorithm's test config beats
the random policy, per seed, so ``tests/test_agents.py`` can hold over any trajectory.

XLA:CPU compiles other code for other instruction sets (AVX2, AVX-512), so one config and
seed follows another trajectory on another machine: a test that asks one seed to learn
rests on luck. This runs ``config`` (the test's) on --seeds seeds per algorithm, scores each
seed with ``learned`` (the test's rule) and writes the pass count per algorithm with its
95% Clopper-Pearson interval, and the chance that the test's k-of-n rule fails at the rate
seen and at the interval's low end. Run it under ``XLA_FLAGS=--xla_cpu_max_isa=AVX`` (or AVX2, ...) too: each
ISA is another set of trajectories. The rule is checked every CHECK_EVERY env steps, and a
seed counts once a check finds it learned, as in the test. Writes
benchmarks/results/learning_floor-<isa>.json, the ISA XLA compiled for (avx512, avx2, ...).

    python -m benchmarks.learning_floor [--seeds 32] [--algorithms ddpg td3 ...] [--set alpha_init=1 ...]
"""
from __future__ import annotations

import argparse
import math
import os
import re

import numpy as np

from jaxddpg.config import Config
from jaxddpg.episodes import episodes

STEPS = {"ddpg": 8_000, "ddpg-independent": 8_000, "maddpg": 12_000, "td3": 12_000, "sac": 8_000, "masac": 12_000, "crossq": 8_000}
"""The test's budget per algorithm, in env steps of one env (1k of them the random warm-up):
a learner per racket (maddpg, masac) and one that updates its actor every other step (td3)
need more."""
SEEDS, NEEDED = 4, 2
"""The test's rule: at least NEEDED of SEEDS seeds (0..SEEDS-1) learn."""
RANDOM_AVERAGE, RANDOM_LENGTH = 0.0156, 18
"""The random policy's average episode score and length on Tennis (tests/test_env.py)."""


CHECK_EVERY = 1_000
"""Env steps between the checks of the test's rule: a seed has learned once a check finds it so."""


def config(algorithm: str, steps: int | None = None, **changes) -> Config:
    """The test's config of ``algorithm``: its defaults at ``STEPS`` (or ``steps``), batch 256
    (and ``changes``, for a measurement off the test's config)."""
    steps = steps or STEPS[algorithm]
    return Config(algorithm=algorithm, total_steps=steps, batch_size=256, buffer_size=2 * steps, chunk_steps=CHECK_EVERY,
                  eval_episodes=0, **changes)


def learned(scores: np.ndarray, lengths: np.ndarray) -> bool:
    """A run that learned returns the ball: its last 100 episodes average over 3x the random
    policy's score, in rallies over 22 steps (an untouched serve lasts 15)."""
    return bool(len(scores) >= 100 and scores[-100:].mean() > 0.05 and lengths[-100:].mean() > 22)


def seeds_learned(algorithm: str, seeds: int, first: int = 0, steps: int | None = None, **changes) -> list[int | None]:
    """For each of ``seeds`` runs of ``algorithm``'s test config (seeds first, first+1, ...),
    the env steps at the first check that found it learned (None: none did). The set stops
    once every run has learned: a check sees only the past, so stopping changes no verdict."""
    import jax

    from jaxddpg.runner import run

    logs, when = [], [None] * seeds

    def check(chunk) -> bool:
        logs.append((chunk.log.done, chunk.log.score, chunk.log.length))
        done, score, length = (np.concatenate(parts, axis=1) for parts in zip(*logs))
        for i in range(seeds):
            if when[i] is None and learned(*episodes(done[i], score[i], length[i])):
                when[i] = chunk.steps_done
        return all(w is not None for w in when)

    run(config(algorithm, steps, **changes), np.stack([jax.random.PRNGKey(s) for s in range(first, first + seeds)]),
        progress=False, stop_when_solved=False, on_chunk=check)
    return when


def clopper_pearson(k: int, n: int) -> tuple[float, float]:
    """The exact 95% interval of a success rate seen k times in n."""
    from scipy.stats import beta

    low = 0.0 if k == 0 else float(beta.ppf(0.025, k, n - k + 1))
    high = 1.0 if k == n else float(beta.ppf(0.975, k + 1, n - k))
    return low, high


def rule_fails(p: float, n: int = SEEDS, needed: int = NEEDED) -> float:
    """The chance that fewer than ``needed`` of ``n`` independent seeds learn, each with chance ``p``."""
    return sum(math.comb(n, i) * p ** i * (1 - p) ** (n - i) for i in range(needed))


def main() -> None:
    from jaxddpg import compile_cache
    from jaxddpg.devices import set_up_process

    set_up_process()
    compile_cache.enable()
    from benchmarks import host
    from benchmarks.common import count, machine, read, seed_number, table, write
    from jaxddpg import AGENTS
    from jaxddpg.grid import parse_grid

    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seeds", type=count, default=32)
    parser.add_argument("--first-seed", type=seed_number, default=0)
    parser.add_argument("--algorithms", nargs="+", choices=list(AGENTS), default=list(AGENTS))
    parser.add_argument("--total-steps", type=count, default=None, help="instead of the test's budget (STEPS)")
    parser.add_argument("--set", nargs="+", default=[], metavar="FIELD=VALUE", help="config fields changed from the test's")
    args = parser.parse_args()
    try:
        changes = {k: v[0] for k, v in parse_grid(args.set, config(args.algorithms[0])).items()}
    except ValueError as e:
        parser.error(str(e))
    isa = re.search(r"--xla_cpu_max_isa=(\w+)", os.environ.get("XLA_FLAGS", ""))
    results, rows = {}, []
    for name in args.algorithms:
        when = seeds_learned(name, args.seeds, args.first_seed, args.total_steps, **changes)
        passed = [w is not None for w in when]
        k = sum(passed)
        low, high = clopper_pearson(k, args.seeds)
        steps = config(name, args.total_steps).total_steps
        results[name] = {"machine": machine() | {"max_isa": isa.group(1) if isa else None},
                         "total_steps": steps, "check_every": CHECK_EVERY, "learned": passed, "learned_at": when, "count": k,
                         "interval": [low, high],
                         "rule_fails_at_low": rule_fails(low), "rule_fails_at_rate": rule_fails(k / args.seeds)}
        at = [w for w in when if w is not None]
        rows.append([name, f"{steps:,}", f"{k}/{args.seeds}", f"{np.median(at):,.0f}" if at else "-", f"[{low:.2f}, {high:.2f}]",
                     f"{rule_fails(k / args.seeds):.4f}",
                     f"{rule_fails(low):.3f}",
                     ", ".join(str(args.first_seed + i) for i, ok in enumerate(passed) if not ok) or "-"])
        print(rows[-1], flush=True)
    name = (f"learning_floor-{host.compiled_for()}" + (f"-{args.total_steps}" if args.total_steps else "")
            + "".join(f"-{k}={v}" for k, v in changes.items()))
    earlier = (read(name) or {}).get("algorithms", {})  # the algorithms this run did not measure are kept, with their machine
    write(name, {"seeds": args.seeds, "first_seed": args.first_seed, "rule": f"{NEEDED} of {SEEDS}", "set": changes,
                 "max_isa": isa.group(1) if isa else None, "algorithms": earlier | results})
    print(table(["algorithm", "env steps", "seeds learned", "median env steps to learn", "95% interval",
                 f"P({NEEDED}-of-{SEEDS} fails) at the rate seen", "at the interval's low end", "seeds that did not"], rows))


if __name__ == "__main__":
    main()
