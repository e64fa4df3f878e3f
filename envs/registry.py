"""The multi-agent envs jaxddpg trains on, each with its task (the score and solve rule).

An env here follows ``brax.envs.base.Env`` for many agents: ``reset(key)`` and
``step(state, action)`` with ``obs`` (agents, observation_size), ``action`` (agents,
action_size) in [-1, 1], ``reward`` (agents,), a scalar ``done``, and ``info`` holding
``terminated`` (no bootstrap), ``truncation`` (the time limit), ``returns`` (agents,) and
``steps``; it has ``num_agents``, ``observation_size``, ``action_size`` and ``max_steps``.
Adding an env is one module that provides such a class and one line in ``ENVS``.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Callable

import jax
import jax.numpy as jnp
import numpy as np

SCORES = ("max", "mean", "sum")


@dataclass(frozen=True)
class Task:
    """How an episode is scored and when a run counts as solved.

    score: how the agents' episode returns become one episode score (Tennis: the max, the
    Udacity rule); solved: the first ``window``-episode average score >= ``target`` (None:
    the task has no solve line); marks: greedy (noise-free) scores whose first crossing a
    run's summary reports, in env steps and seconds, as peers that report evaluation scores do;
    teams: a competitive task's sides, (name, agent indices) each, scored apart (each team's
    score is the mean of its agents' returns); the episode score, and with it the window,
    target and marks, then reads the first team's agents only."""

    score: str = "max"
    window: int = 100
    target: float | None = 0.5
    marks: tuple[float, ...] = ()
    teams: tuple[tuple[str, tuple[int, ...]], ...] = ()

    def __post_init__(self):
        if self.score not in SCORES:
            raise ValueError(f"Task.score={self.score!r}: expected one of {SCORES}")
        if self.window < 1:
            raise ValueError(f"Task.window={self.window}: must be >= 1")
        members = [i for _, agents in self.teams for i in agents]
        names = [name for name, _ in self.teams]
        if len(set(names)) != len(names) or len(set(members)) != len(members) or min(members, default=0) < 0 \
                or not all(agents for _, agents in self.teams):
            raise ValueError(f"Task.teams={self.teams!r}: expected distinct names over disjoint, non-empty sets of agent indices")

    def episode_score(self, returns: jax.Array) -> jax.Array:
        """returns: (..., agents) -> (...)."""
        if self.teams:
            returns = returns[..., jnp.asarray(self.teams[0][1])]
        return {"max": jnp.max, "mean": jnp.mean, "sum": jnp.sum}[self.score](returns, axis=-1)

    def team_scores(self, returns: np.ndarray) -> dict[str, np.ndarray]:
        """Each team's score, the mean of its agents' returns: returns (..., agents) -> {name: (...)}."""
        returns = np.asarray(returns, np.float32)
        return {name: returns[..., list(agents)].mean(-1) for name, agents in self.teams}


def _tennis(max_steps: int | None, ball_velocity_bug: bool = True):
    from envs.tennis import MAX_STEPS, Tennis

    return Tennis(ball_velocity_bug=ball_velocity_bug, max_steps=max_steps or MAX_STEPS)


def _tennis_competitive(max_steps: int | None):
    from envs.tennis_competitive import MAX_STEPS, TennisCompetitive

    return TennisCompetitive(max_steps or MAX_STEPS)


def _mpe(name: str):
    def make(max_steps: int | None):
        from envs.mpe import MPE

        return MPE(name, **({} if max_steps is None else {"max_steps": max_steps}))

    return make


def _gymnax(name: str):
    def make(max_steps: int | None):
        from envs.gymnax import Gymnax

        return Gymnax(name, max_steps)

    return make


def _brax(name: str, limit: int):
    def make(max_steps: int | None):
        from envs.brax import Brax

        return Brax(name, limit if max_steps is None else max_steps)

    return make


def _slimevolley(seats: int):
    def make(max_steps: int | None):
        from envs.slimevolley import MAX_STEPS, SlimeVolley

        return SlimeVolley(seats, MAX_STEPS if max_steps is None else max_steps)

    return make


@dataclass(frozen=True)
class EnvEntry:
    """make(max_steps, **options) builds the env (max_steps None: its own limit); options names
    the keyword options it takes, each read from the Config field of that name; num_agents is
    known without building it; builtin: the env has a built-in policy that can take a seat
    (its ``seat_builtin(state, seats)``)."""

    make: Callable
    num_agents: int
    task: Task
    about: str
    options: tuple[str, ...] = ()
    builtin: bool = False

    @property
    def two_seat(self) -> bool:
        """A game of two sides of one agent each: what self-play and the league play."""
        return self.num_agents == 2 and [len(agents) for _, agents in self.task.teams] == [1, 1]


ENVS = {
    "tennis": EnvEntry(_tennis, 2, Task("max", 100, 0.5, (0.5, 2.0)), "Unity ML-Agents v0.4 Tennis (the Udacity build)",
                       options=("ball_velocity_bug",)),
    # zero-sum: a point per episode, scored as racket A's return (+1 won, -1 lost, 0 drawn at the limit)
    "tennis-competitive": EnvEntry(_tennis_competitive, 2, Task("sum", 100, None, teams=(("A", (0,)), ("B", (1,)))),
                                   "Unity ML-Agents 0.14-1.x Tennis, zero-sum (a point per episode, +1/-1)", builtin=True),
    "jaxmarl/MPE_simple_spread_v3": EnvEntry(_mpe("MPE_simple_spread_v3"), 3, Task("mean", 100, None),
                                             "JaxMARL's MPE simple_spread, 3 agents, continuous actions"),
    "jaxmarl/MPE_simple_reference_v3": EnvEntry(_mpe("MPE_simple_reference_v3"), 2, Task("mean", 100, None),
                                                "JaxMARL's MPE simple_reference, 2 agents, continuous moves and messages"),
    # competitive: the sides in JaxMARL's agent order, adversaries first, so the episode score is theirs
    "jaxmarl/MPE_simple_tag_v3": EnvEntry(_mpe("MPE_simple_tag_v3"), 4,
                                          Task("mean", 100, None, teams=(("adversaries", (0, 1, 2)), ("agents", (3,)))),
                                          "JaxMARL's MPE simple_tag, 3 chasers and 1 runner, continuous actions"),
    "jaxmarl/MPE_simple_adversary_v3": EnvEntry(_mpe("MPE_simple_adversary_v3"), 3,
                                                Task("mean", 100, None, teams=(("adversaries", (0,)), ("agents", (1, 2)))),
                                                "JaxMARL's MPE simple_adversary, 1 adversary and 2 agents, continuous actions"),
    # the usual solved line, -200, as both the training average's target and a greedy mark
    "gymnax/Pendulum-v1": EnvEntry(_gymnax("Pendulum-v1"), 1, Task("sum", 100, -200.0, (-200.0,)),
                                   "gymnax's Pendulum-v1 (Gymnasium's swing-up), one agent"),
    # Brax's MuJoCo envs on its mjx backend; limits and solved lines: Gymnasium's v5 registrations
    "brax/inverted_double_pendulum": EnvEntry(_brax("inverted_double_pendulum", 1000), 1, Task("sum", 100, 9100.0, (9100.0,)),
                                              "Brax's inverted_double_pendulum (mjx), one agent"),
    "brax/reacher": EnvEntry(_brax("reacher", 50), 1, Task("sum", 100, -3.75, (-3.75,)), "Brax's reacher (mjx), one agent"),
    "brax/halfcheetah": EnvEntry(_brax("halfcheetah", 1000), 1, Task("sum", 100, 4800.0, (4800.0,)),
                                 "Brax's halfcheetah (mjx), one agent"),
    # slimevolleygym's score (the right seat's return, in [-5, 5]); the marks: its table's rows against
    # the built-in policy (GA self-play 0.353, PPO self-play -0.371, PPO 1.377)
    # the built-in policy on the left, and (for -2p) in the greedy evaluation's left seat
    "evojax/slimevolley": EnvEntry(_slimevolley(1), 1, Task("sum", 100, None, (-0.371, 0.353, 1.377)),
                                   "evojax's Slime Volleyball, the right seat against the built-in policy"),
    "evojax/slimevolley-2p": EnvEntry(_slimevolley(2), 2, Task("sum", 100, None, (-0.371, 0.353, 1.377),
                                                               teams=(("right", (0,)), ("left", (1,)))),
                                      "evojax's Slime Volleyball, two seats (zero-sum)", builtin=True),
}
RENAMED = {"mpe-spread": "jaxmarl/MPE_simple_spread_v3"}
"""Earlier names of envs, refused with their new one."""


def check_name(name: str) -> None:
    """Refuses a name that is not in ``ENVS``, naming the new name of a renamed env."""
    if name in RENAMED:
        raise ValueError(f"env {name!r} is now called {RENAMED[name]!r}")
    if name not in ENVS:
        raise ValueError(f"unknown env {name!r}; expected one of {tuple(ENVS)}")


def taking(option: str) -> tuple[str, ...]:
    """The envs that take ``option``."""
    return tuple(name for name, entry in ENVS.items() if option in entry.options)


def make(name: str, max_steps: int | None = None, **options):
    """The env ``name`` with its own ``options`` (an option it does not take is refused)."""
    check_name(name)
    entry = ENVS[name]
    for option in options:
        if option not in entry.options:
            raise ValueError(f"env {name!r} takes no option {option!r} (its options: {', '.join(entry.options) or 'none'})")
    return entry.make(max_steps, **options)
