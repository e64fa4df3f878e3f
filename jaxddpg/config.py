"""Training configuration: one documented dataclass, checked before anything compiles."""
from __future__ import annotations

import dataclasses
import math

import numpy as np
from collections import namedtuple
from dataclasses import dataclass, field
from functools import cache

from envs.registry import ENVS, SCORES, taking
from envs.registry import check_name as check_env
from jaxddpg.agents import AGENTS, SAMPLING, SHARED, TARGETLESS

NORMS = ("none", "layer", "batch", "renorm")
NOISES = ("ou", "gaussian")
REPLAYS = ("uniform", "prioritized")
OPPONENTS = ("learner", "pool", "builtin")
TWO_SEAT = tuple(name for name, entry in ENVS.items() if entry.two_seat)
"""The envs of two sides of one agent each, whose second seat ``opponent`` chooses."""
NOISY = tuple(a for a in AGENTS if a not in SAMPLING)
"""The algorithms that explore with noise added to a deterministic policy."""
TARGETED = tuple(a for a in AGENTS if a not in TARGETLESS)
"""The algorithms with target networks, which tau moves."""


ALGORITHM_DEFAULTS = {
    "ddpg": {"lr_actor": 7e-4, "lr_critic": 1.8e-3, "tau": 0.07, "ou_sigma": 0.11, "noise_decay": 0.9996},
    "td3": {"lr_actor": 9e-4, "lr_critic": 1.4e-3, "tau": 0.07, "noise_decay": 0.9997},
}
"""Per algorithm, the traced fields whose default is its own rather than the field's: shared
DDPG's and TD3's were chosen by an Optuna study and confirmed on held-out seeds
(``benchmarks/defaults.py``, docs/results.md; SAC's study found none faster than the fields');
``PRESETS["ddpg-0.1"]`` keeps the ones before."""


class AlgorithmDefault(float):
    """A traced field's value that nobody set: ``Config`` makes it its algorithm's default
    (``ALGORITHM_DEFAULTS``, else the field's), anew whenever the algorithm changes, so
    ``Config().replace(algorithm="td3")`` has td3's defaults and not ddpg's."""


def traced(default: float, space: tuple[float, float, str] | None = None, **read_with: tuple[str, ...]):
    """A hyperparameter that changes no array shape: a traced scalar of the compiled program, so
    a sweep's values of it share one compile. space: (low, high, "log" or "linear"), the range
    a search draws it from (``jaxddpg.space``; None: a search needs one given). ``read_with``:
    the settings under which a run reads it, as field=values (``algorithm=("td3",)``; none:
    every run)."""
    default = AlgorithmDefault(default) if isinstance(default, float) else default
    return field(default=default, metadata={"traced": True, "read_with": read_with, "space": space})


def option(default, **read_with: tuple[str, ...]):
    """A static field that only some runs read: ``read_with`` as for ``traced``."""
    return field(default=default, metadata={"read_with": read_with})


@dataclass(frozen=True)
class Config:
    """One training: an algorithm (``jaxddpg.agents``) on a multi-agent env (``envs.registry``).

    The default is shared DDPG on Tennis: one actor-critic drives both rackets. Defaults keep
    the write-up's batch 512, buffer 1e6, gamma 0.99, OU theta 0.15, 64-64 networks with batch
    norm and one update per env step. They change what kept runs here from solving
    (docs/results.md; ``WRITEUP_HYPERPARAMETERS`` has the write-up's): no L2 weight decay (its
    1e-4 collapsed most runs), OU noise decaying by a factor per env step to a floor of 5%
    (constant noise capped the average near 0.2), a larger tau, and 1000 uniform-random
    warm-up steps. Shared DDPG's and TD3's rates, tau and noise are their own
    (``ALGORITHM_DEFAULTS``), chosen by a search; the other algorithms keep the fields' defaults.

    Fields made with ``traced(...)`` are traced scalars (``Config.hyper()``): a sweep over
    them shares one compiled program. Every other field changes a shape or the program.
    """

    algorithm: str = "ddpg"
    """Learner: ddpg (one actor-critic shared by all agents), ddpg-independent (one per agent,
    each on its own observation), maddpg (per-agent actors, centralised critics), td3 (shared,
    twin critics, target smoothing, delayed actor), sac (shared, tanh-Gaussian actor, twin
    critics, learned temperature), masac (per-agent SAC actors, centralised twin critics),
    crossq (shared SAC without targets, batch renorm, one critic batch of s and s')."""
    env: str = "tennis"
    """Env, a key of ``envs.registry.ENVS``: tennis (Unity ML-Agents v0.4 Tennis), tennis-competitive,
    jaxmarl/MPE_* (the ``jaxmarl`` extra), gymnax/Pendulum-v1 (``gymnax``), brax/*, or
    evojax/slimevolley and evojax/slimevolley-2p (``evojax``); the README's Envs table lists them."""
    total_steps: int = 300_000
    """Env-step budget per seed (each env step moves every agent once, in every parallel env)."""
    num_envs: int = 1
    """Parallel envs per seed (the write-up ran 1)."""
    batch_size: int = 512
    """Minibatch per update: agent transitions for shared learners, joint env steps otherwise."""
    buffer_size: int = 1_000_000
    """Replay capacity in agent transitions; it stores buffer_size // agents joint env steps."""
    replay: str = "uniform"
    """Replay sampling: uniform, or prioritized (Schaul et al. 2016, proportional: a sample's
    probability goes as (|TD error| + per_eps) ** per_alpha, its critic loss is weighted by
    importance weights with exponent per_beta annealed to 1)."""
    per_alpha: float = traced(0.6, (0.0, 1.0, "linear"), replay=("prioritized",))
    """prioritized: how strongly priorities shape sampling (0: uniform)."""
    per_beta: float = traced(0.4, (0.0, 1.0, "linear"), replay=("prioritized",))
    """prioritized: the importance-weight exponent at the start, raised linearly to 1 at total_steps."""
    per_eps: float = traced(1e-6, replay=("prioritized",))
    """prioritized: added to |TD error| so no transition's priority is 0."""
    gamma: float = traced(0.99, (0.9, 0.999, "linear"))
    """Discount factor."""
    lr_actor: float = traced(1e-3, (1e-5, 1e-2, "log"))
    """Adam learning rate of the actor (the write-up: 5e-4)."""
    lr_critic: float = traced(1e-3, (1e-5, 1e-2, "log"))
    """Adam learning rate of the critic."""
    weight_decay: float = traced(0.0, (1e-7, 1e-3, "log"))
    """L2 weight decay of the critic, added to its gradient as torch Adam's weight_decay does
    (the write-up: 1e-4, which made most runs here collapse to a racket that never touches the ball)."""
    tau: float = traced(2e-2, (1e-3, 0.2, "log"), algorithm=TARGETED)
    """Soft target update rate, target <- tau * online + (1 - tau) * target after each update
    (the write-up: 1e-3)."""
    tau_early: float = traced(0.0, algorithm=TARGETED)
    """tau used instead while the run's 100-episode average is below tau_early_below (0: off).
    A public Tennis DDPG by the write-up's author sets tau 0.2 below 0.15, then 0.045."""
    tau_early_below: float = traced(0.15, algorithm=TARGETED)
    """The 100-episode average under which tau_early applies."""
    grad_clip: float = traced(1.0, (0.1, 10.0, "log"))
    """Global-norm clip of the critic gradient (the write-up clipped the critic); 0 disables it."""
    hidden: tuple[int, ...] = (64, 64)
    """Hidden-layer widths of both the actor and the critic."""
    norm: str = option("batch", algorithm=tuple(a for a in AGENTS if a not in TARGETLESS))
    """Normalisation: none, layer or batch after the first hidden layer (batch: the write-up's
    choice), or renorm, batch renormalisation of the input and after every hidden layer
    (crossq's placement, which crossq always uses)."""
    noise: str = option("ou", algorithm=NOISY)
    """Exploration noise: ou (Ornstein-Uhlenbeck, per agent and per env) or gaussian."""
    ou_theta: float = traced(0.15, (0.01, 1.0, "log"), algorithm=NOISY, noise=("ou",))
    """OU mean reversion per env step."""
    ou_sigma: float = traced(0.3, (0.05, 1.0, "log"), algorithm=NOISY)
    """OU (or Gaussian) exploration noise scale (the write-up: 0.2)."""
    noise_decay: float = traced(0.9999, (0.999, 1.0, "linear"), algorithm=NOISY)
    """Noise scale multiplier per env step (1 keeps it constant); 0.9999 leaves 37% of the
    noise after 10k env steps and reaches the floor after 30k."""
    noise_min: float = traced(0.05, (0.0, 0.3, "linear"), algorithm=NOISY)
    """Floor of the decayed noise scale, as a fraction of the initial scale."""
    policy_delay: int | None = option(None, algorithm=("td3", "crossq"))
    """td3, crossq: critic updates per actor update (and td3's target update); None: the
    paper's, td3 2 (Fujimoto et al. 2018), crossq 3 (Bhatt et al. 2024)."""
    target_noise: float = traced(0.2, (0.05, 0.5, "log"), algorithm=("td3",))
    """td3: std of the Gaussian noise on the target action (target policy smoothing)."""
    target_noise_clip: float = traced(0.5, (0.1, 1.0, "log"), algorithm=("td3",))
    """td3: the target noise is clipped to +-this."""
    alpha_init: float = traced(0.01, (1e-3, 1.0, "log"), algorithm=SAMPLING)
    """sac, masac, crossq: the temperature alpha at the start, learned from there towards the
    target entropy -|A| (SB3 and CleanRL start at 1, an entropy bonus that outweighs Tennis's
    0.1 per hit for thousands of updates: docs/algorithms.md)."""
    learning_starts: int = 1_000
    """Env steps of uniform random actions, filling the buffer, before the first update."""
    updates_per_step: int = 1
    """Gradient updates after each env step that updates (the write-up: 1)."""
    update_every: int = 1
    """Update after every k-th env step only (1: every step). With updates_per_step it sets
    the updates per env step of all envs, updates_per_step / update_every, which many envs
    per seed (PureJaxRL, FastTD3 layouts) usually run below or above 1."""
    max_episode_steps: int | None = None
    """Time limit of an episode in env steps (None: the env's own, Tennis 1000 as in the
    Udacity notebooks, MPE 25)."""
    ball_velocity_bug: bool = option(True, env=taking("ball_velocity_bug"))
    """tennis: use the Udacity build's observation, whose entries 6-7 repeat the racket's velocity."""
    opponent: str = option("learner", env=TWO_SEAT)
    """Who plays a two-seat game's second seat (agent 1): learner (the learner itself, which
    learns from both seats), pool (self-play as ML-Agents plays it: the latest learner or one of
    its past selves, drawn per env; the learner learns from its own seat, and from both while
    it plays itself) or builtin (the env's built-in policy; the learner learns from its seat).
    pool and builtin need an algorithm shared by both seats (ddpg, td3, sac, crossq)."""
    pool_window: int = option(10, opponent=("pool",))
    """pool: past selves kept, the oldest replaced first (ML-Agents' window)."""
    pool_save_every: int = traced(50_000, opponent=("pool",))
    """pool: env steps between snapshots of the learner into the pool (ML-Agents' save_steps)."""
    pool_swap_every: int = traced(2_000, opponent=("pool",))
    """pool: an env draws a new opponent when an episode starts at least this many env steps
    after its last draw (ML-Agents' swap_steps; 0: every episode)."""
    pool_latest: float = traced(0.5, (0.0, 1.0, "linear"), opponent=("pool",))
    """pool: the share of draws that pick the latest learner (ML-Agents' play_against_latest_model_ratio)."""
    chunk_steps: int = 5_000
    """Env steps per compiled chunk: progress, checkpoints and the greedy evaluation happen between chunks."""
    eval_episodes: int = 16
    """Noise-free episodes played (vmapped, each from a fresh reset) after every chunk; their
    mean score is the run's greedy score (0: none)."""
    solve_metric: str | None = None
    """How the agents' episode returns become the score whose 100-episode average decides
    solving: max (the Udacity rule), mean (the write-up's printed score, stricter) or sum;
    None: the env's own rule (Tennis: max)."""

    def __post_init__(self):
        own = ALGORITHM_DEFAULTS.get(self.algorithm, {})
        for name in _DEFAULTED:
            if isinstance(getattr(self, name), AlgorithmDefault):
                object.__setattr__(self, name, AlgorithmDefault(own.get(name, _FIELDS[name].default)))
        validate(self)

    def replace(self, **changes) -> "Config":
        return dataclasses.replace(self, **changes)

    def for_algorithm(self, algorithm: str) -> "Config":
        """This config with another algorithm, the settings that algorithm does not read back
        at their defaults (crossq: norm and tau; sac: the noise settings): one base for a
        table of algorithms."""
        values = {**{f.name: getattr(self, f.name) for f in dataclasses.fields(self)}, "algorithm": algorithm}
        for f in dataclasses.fields(self):  # in order: a setting another one's reading depends on comes first
            if any(values[setting] not in allowed for setting, allowed in f.metadata.get("read_with", {}).items()):
                values[f.name] = f.default
        return Config(**values)

    def hyper(self):
        """This config's traced hyperparameters for its algorithm, as float32 scalars."""
        return hyper_type(self.algorithm)(*(np.float32(getattr(self, f)) for f in traced_fields(self.algorithm)))


def traced_fields(algorithm: str | None = None) -> tuple[str, ...]:
    """The traced Config fields (that ``algorithm`` reads; None: of every algorithm)."""
    out = []
    for f in dataclasses.fields(Config):
        if f.metadata.get("traced"):
            users = f.metadata["read_with"].get("algorithm")
            if algorithm is None or users is None or algorithm in users:
                out.append(f.name)
    return tuple(out)


def unread(c: Config, name: str) -> str | None:
    """Why a run of ``c`` does not read field ``name`` ("read with algorithm=td3 only, not
    with algorithm=ddpg"), or None where it does."""
    for setting, values in _FIELDS[name].metadata.get("read_with", {}).items():
        if getattr(c, setting) not in values:
            return f"read with {setting}={'/'.join(values)} only, not with {setting}={getattr(c, setting)}"
    return None


def reading(c: Config, name: str) -> Config:
    """``c`` with the fewest settings changed so that its runs read field ``name`` (the first
    value of each ``read_with`` setting it fails): where a value of ``name`` can be checked."""
    needs = {s: values[0] for s, values in _FIELDS[name].metadata.get("read_with", {}).items() if getattr(c, s) not in values}
    return c.replace(**needs) if needs else c


def check_read(c: Config, given: dict[str, str]) -> None:
    """Refuses the fields that a run of ``c`` does not read, whatever their value: ``given``
    maps each field set to where it was set (a flag, --grid, a preset), named in the error."""
    for name, where in given.items():
        why = unread(c, name)
        if why is not None:
            raise ValueError(f"{where} sets {name}, which is {why}")


def fields_in(argv: list[str]) -> dict[str, str]:
    """The Config fields a command line sets, each with its flag (``--policy-delay``,
    ``--no-ball-velocity-bug``)."""
    out = {}
    for arg in argv:
        if arg.startswith("--"):
            flag = arg.partition("=")[0]
            name = flag[2:].replace("-", "_")
            name = name if name in _FIELDS else name.removeprefix("no_")
            if name in _FIELDS:
                out[name] = flag
    return out


@cache
def hyper_type(algorithm: str) -> type:
    """The traced-hyperparameter record of ``algorithm``: a NamedTuple (a pytree, so a batch of
    them vmaps and shards) whose fields are derived from the ``traced`` declarations."""
    return namedtuple(f"Hyper_{algorithm.replace('-', '_')}", traced_fields(algorithm))


WRITEUP_HYPERPARAMETERS = {"lr_actor": 5e-4, "lr_critic": 1e-3, "tau": 1e-3, "ou_sigma": 0.2, "weight_decay": 1e-4,
                           "noise_decay": 1.0, "noise_min": 0.0, "learning_starts": 256}
"""The write-up's values where the defaults differ: ``Config(**WRITEUP_HYPERPARAMETERS)``.
It learned once the buffer held one batch (512 transitions: 256 env steps)."""


DDPG_0_1 = {"lr_actor": 1e-3, "lr_critic": 1e-3, "tau": 2e-2, "ou_sigma": 0.3, "noise_decay": 0.9999}
"""``--preset ddpg-0.1``: shared DDPG's defaults up to jaxddpg 0.1, which the tables of
docs/results.md dated before 2026-12-24 ran at; TD3's too (``--algorithm td3 --preset
ddpg-0.1``). The other algorithms' defaults are unchanged."""

FAST = {**DDPG_0_1, "num_envs": 16, "batch_size": 384, "chunk_steps": 1_000}
"""``--preset fast`` (shared DDPG): the fastest wall-clock to solve found on 2 CPU cores
(``benchmarks.fast_frontier``): many envs per seed, episodes finishing in parallel, a batch
of 384 (each update ~1.3x cheaper than 512, for about as many updates to solve), and short
chunks so a run stops soon after it solves. It keeps 0.1's rates, tau and noise: in this
layout the searched defaults took fewer episodes to solve but longer (docs/results.md)."""

PRESETS = {"fast": FAST, "ddpg-0.1": DDPG_0_1}
"""Named Config overrides for ``python -m jaxddpg.train --preset NAME`` (flags given beside
it still win)."""



def _fail(field: str, value, why: str):
    raise ValueError(f"Config.{field}={value!r}: {why}")


def check_count(flag: str, value, low: int = 1) -> None:
    """Refuses a CLI count below ``low`` (or not an int), naming the flag: 0 is never read as
    "not given", which is None."""
    if not isinstance(value, int) or isinstance(value, bool) or value < low:
        raise ValueError(f"{flag}={value!r}: must be an integer >= {low}")


def check_seconds(flag: str, value) -> None:
    """Refuses a duration that is not a finite number of seconds >= 0, naming the flag."""
    if not isinstance(value, (int, float)) or isinstance(value, bool) or not math.isfinite(value) or value < 0:
        raise ValueError(f"{flag}={value!r}: must be a finite number of seconds >= 0")


def validate(c: Config) -> None:
    """Raises ValueError naming the first bad field."""
    ints = {
        "total_steps": 1, "num_envs": 1, "batch_size": 1, "buffer_size": 1, "learning_starts": 0,
        "updates_per_step": 1, "update_every": 1, "chunk_steps": 1, "eval_episodes": 0,
    }
    for name in ("max_episode_steps", "policy_delay"):
        if getattr(c, name) is not None:
            ints[name] = 1
    for name, low in ints.items():
        v = getattr(c, name)
        if not isinstance(v, int) or isinstance(v, bool):
            _fail(name, v, "must be an int")
        if v < low:
            _fail(name, v, f"must be >= {low}")
    if c.algorithm not in AGENTS:
        _fail("algorithm", c.algorithm, f"unknown algorithm; expected one of {tuple(AGENTS)}")
    try:
        check_env(c.env)
    except ValueError as e:
        _fail("env", c.env, str(e))
    for name in traced_fields():
        v = getattr(c, name)
        if not isinstance(v, (int, float)) or isinstance(v, bool) or not math.isfinite(v):
            _fail(name, v, "must be a finite number")
        with np.errstate(over="ignore"):
            if not np.isfinite(np.float32(v)):
                _fail(name, v, "overflows float32, the dtype the run computes in")
        if v != 0 and np.float32(v) == 0:
            _fail(name, v, "is 0 in float32, the dtype the run computes in")
    if not 0.0 <= c.gamma <= 1.0:
        _fail("gamma", c.gamma, "must be in [0, 1]")
    for name in ("lr_actor", "lr_critic", "alpha_init"):
        if getattr(c, name) <= 0:
            _fail(name, getattr(c, name), "must be > 0")
    if not 0.0 < c.tau <= 1.0:
        _fail("tau", c.tau, "must be in (0, 1]")
    if not 0.0 <= c.tau_early <= 1.0:
        _fail("tau_early", c.tau_early, "must be in [0, 1] (0: off)")
    if c.replay not in REPLAYS:
        _fail("replay", c.replay, f"unknown choice; expected one of {REPLAYS}")
    if c.solve_metric is not None and c.solve_metric not in SCORES:
        _fail("solve_metric", c.solve_metric, f"unknown choice; expected one of {SCORES} (or None: the env's rule)")
    if not 0.0 <= c.per_beta <= 1.0:
        _fail("per_beta", c.per_beta, "must be in [0, 1]")
    for name in ("weight_decay", "grad_clip", "ou_theta", "ou_sigma", "noise_min", "target_noise", "target_noise_clip", "per_alpha"):
        if getattr(c, name) < 0:
            _fail(name, getattr(c, name), "must be >= 0")
    if c.ou_theta > 1.0:
        _fail("ou_theta", c.ou_theta, "must be <= 1 (a per-step mean reversion)")
    if not 0.0 < c.noise_decay <= 1.0:
        _fail("noise_decay", c.noise_decay, "must be in (0, 1]")
    if c.noise_min > 1.0:
        _fail("noise_min", c.noise_min, "must be <= 1 (a fraction of the initial scale)")
    if c.per_eps <= 0:
        _fail("per_eps", c.per_eps, "must be > 0 (a priority of 0 is never sampled again)")
    if not isinstance(c.hidden, tuple) or not c.hidden or not all(isinstance(h, int) and not isinstance(h, bool) and h > 0 for h in c.hidden):
        _fail("hidden", c.hidden, "must be a non-empty tuple of positive ints")
    if c.norm not in NORMS:
        _fail("norm", c.norm, f"unknown choice; expected one of {NORMS}")
    if c.noise not in NOISES:
        _fail("noise", c.noise, f"unknown choice; expected one of {NOISES}")
    if not isinstance(c.ball_velocity_bug, bool):
        _fail("ball_velocity_bug", c.ball_velocity_bug, "must be a bool")
    if c.opponent not in OPPONENTS:
        _fail("opponent", c.opponent, f"unknown choice; expected one of {OPPONENTS}")
    if c.opponent != "learner" and c.algorithm not in SHARED:
        _fail("opponent", c.opponent, f"needs a learner shared by both seats (one of {SHARED}), not {c.algorithm}'s one per agent")
    if c.opponent == "builtin" and not ENVS[c.env].builtin:
        _fail("opponent", c.opponent, f"env {c.env} has no built-in policy")
    if not isinstance(c.pool_window, int) or isinstance(c.pool_window, bool) or c.pool_window < 1:
        _fail("pool_window", c.pool_window, "must be an integer >= 1")
    for name, low in (("pool_save_every", 1), ("pool_swap_every", 0)):
        v = getattr(c, name)
        if v != int(v) or v < low or v > 2**24:  # traced as float32, exact to 2**24
            _fail(name, v, f"must be a whole number of env steps in [{low}, 2**24]")
    if not 0.0 <= c.pool_latest <= 1.0:
        _fail("pool_latest", c.pool_latest, "must be in [0, 1]")
    if c.batch_size > c.buffer_size:
        _fail("batch_size", c.batch_size, f"exceeds buffer_size={c.buffer_size}")
    agents = ENVS[c.env].num_agents
    if c.buffer_size // agents < c.num_envs:
        _fail("buffer_size", c.buffer_size, f"cannot hold one env step of {c.num_envs} envs x {agents} agents")
    for f in dataclasses.fields(c):
        if getattr(c, f.name) != f.default and f.metadata.get("read_with") and unread(c, f.name):
            _fail(f.name, getattr(c, f.name), unread(c, f.name))


_FIELDS = {f.name: f for f in dataclasses.fields(Config)}
_DEFAULTED = tuple(name for name, f in _FIELDS.items() if isinstance(f.default, AlgorithmDefault))


def _check_algorithm_defaults() -> None:
    """An ALGORITHM_DEFAULTS entry that its algorithm never reads is a typo: refused at import."""
    for name, values in ALGORITHM_DEFAULTS.items():
        if name not in AGENTS:
            raise ValueError(f"ALGORITHM_DEFAULTS[{name!r}]: unknown algorithm; expected one of {tuple(AGENTS)}")
        bad = sorted(set(values) - (set(traced_fields(name)) & set(_DEFAULTED)))
        if bad:
            raise ValueError(f"ALGORITHM_DEFAULTS[{name!r}]: {bad} are not float traced fields that {name} reads")


_check_algorithm_defaults()
