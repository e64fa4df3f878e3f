"""What the test modules share: the tiny config, and with it its compiled programs (within a
process, and across the workers and the subprocesses some tests start, through the session's
persistent cache: tests/conftest.py), and a command line's refusal called in-process."""
import jax
import pytest

from jaxddpg.config import Config

TINY = Config(total_steps=300, learning_starts=100, buffer_size=2048, batch_size=64, hidden=(16, 16), chunk_steps=100, norm="none",
              eval_episodes=0)  # the greedy evaluation has its own tests (test_trainer.py)
"""A test that needs another static field changes only that one."""
PRIORITIZED = TINY.replace(env="jaxmarl/MPE_simple_spread_v3", replay="prioritized")
"""TINY on MPE simple_spread (3 agents, 18 observations, 5 actions: none of Tennis's shapes)
with prioritised replay: where each algorithm's guarantees are checked."""
RUNS = 3
"""Runs per run set in the guarantees' tests: 3 over the suite's 2 devices, padded to 4."""


def keys() -> jax.Array:
    """The guarantees' RUNS keys."""
    return jax.random.split(jax.random.PRNGKey(4), RUNS)


def ctrl_c_at(steps: int):
    """An ``on_chunk`` callback that raises KeyboardInterrupt after the chunk that reaches
    ``steps`` env steps, as a second Ctrl-C there would: before that chunk's save."""

    def callback(chunk):
        if chunk.steps_done == steps:
            raise KeyboardInterrupt

    return callback


GRID = ("buffer_size=2048", "batch_size=64", "learning_starts=100", "chunk_steps=100", "norm=none", "hidden=16x16", "eval_episodes=0")
"""TINY as sweep --grid items (with --total-steps 300)."""


def refused(main, argv: list[str], capsys) -> bool:
    """Whether a command line's ``main``, called in this process, exits 2 before it trains (its
    message is then in ``capsys``): the JAX backends the suite started are left as they are."""
    capsys.readouterr()
    with pytest.raises(SystemExit) as exit_:
        main(argv)
    return exit_.value.code == 2
