"""Training configuration: one documented dataclass, checked before anything compiles."""
from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

NORMS = ("none", "layer", "batch")
NOISES = ("ou", "gaussian")


@dataclass(frozen=True)
class Config:
    """Shared DDPG on Tennis: one actor-critic drives both rackets, one replay buffer.

    Defaults keep the seed write-up's batch 512, buffer 1e6, gamma 0.99, lr critic 1e-3, OU
    theta 0.15, 64-64 networks with batch norm and one update per env step. They change what
    kept runs here from solving (README, "Learning"; ``SEED_HYPERPARAMETERS`` has the seed's):
    no L2 weight decay (the seed's 1e-4 collapsed most runs), OU noise decaying from sigma 0.3
    by 0.9999 per env step to a floor of 5% (constant noise capped the average near 0.2),
    tau 2e-2 and lr actor 1e-3 (picked while the seed's full set, weight decay included,
    collapsed; the seed's tau and lr without its weight decay are untested), and 1000
    uniform-random warm-up steps.
    """

    total_steps: int = 300_000
    """Env-step budget per seed (each env step moves both rackets once, in every parallel env)."""
    num_envs: int = 1
    """Parallel envs per seed (the seed ran 1); each env step adds 2 x num_envs transitions."""
    batch_size: int = 512
    """Minibatch of transitions per update."""
    buffer_size: int = 1_000_000
    """Replay ring-buffer capacity in transitions (one per agent per env step)."""
    gamma: float = 0.99
    """Discount factor."""
    lr_actor: float = 1e-3
    """Adam learning rate of the actor (the seed: 5e-4)."""
    lr_critic: float = 1e-3
    """Adam learning rate of the critic."""
    weight_decay: float = 0.0
    """L2 weight decay of the critic, added to its gradient as torch Adam's weight_decay does
    (the seed: 1e-4, which made most runs here collapse to a racket that never touches the ball)."""
    tau: float = 2e-2
    """Soft target update rate, target <- tau * online + (1 - tau) * target after each update
    (the seed: 1e-3)."""
    grad_clip: float = 1.0
    """Global-norm clip of the critic gradient (the seed clipped the critic); 0 disables it."""
    hidden: tuple[int, ...] = (64, 64)
    """Hidden-layer widths of both the actor and the critic."""
    norm: str = "batch"
    """Normalisation after the first hidden layer: none, layer, or batch (the seed's choice)."""
    noise: str = "ou"
    """Exploration noise: ou (Ornstein-Uhlenbeck, per agent and per env) or gaussian."""
    ou_theta: float = 0.15
    """OU mean reversion per env step."""
    ou_sigma: float = 0.3
    """OU (or Gaussian) noise scale (the seed: 0.2)."""
    noise_decay: float = 0.9999
    """Noise scale multiplier per env step (1 keeps it constant); 0.9999 leaves 37% of the
    noise after 10k env steps and reaches the floor after 30k."""
    noise_min: float = 0.05
    """Floor of the decayed noise scale, as a fraction of the initial scale."""
    learning_starts: int = 1_000
    """Env steps of uniform random actions, filling the buffer, before the first update."""
    updates_per_step: int = 1
    """Gradient updates after each env step that updates (the seed: 1)."""
    update_every: int = 1
    """Update after every k-th env step only (1: every step). With updates_per_step it sets
    the updates per env step of all envs, updates_per_step / update_every, which many envs
    per seed (PureJaxRL, FastTD3 layouts) usually run below or above 1."""
    max_episode_steps: int = 1000
    """Time limit of an episode in env steps (the Udacity notebooks: 1000)."""
    ball_velocity_bug: bool = True
    """Use the Udacity build's observation, whose entries 6-7 repeat the racket's velocity."""
    chunk_steps: int = 5_000
    """Env steps per compiled chunk: progress, early stop and checkpoints happen between chunks."""

    def __post_init__(self):
        validate(self)

    def replace(self, **changes) -> "Config":
        return dataclasses.replace(self, **changes)


SEED_HYPERPARAMETERS = {"lr_actor": 5e-4, "tau": 1e-3, "ou_sigma": 0.2, "weight_decay": 1e-4, "noise_decay": 1.0,
                        "noise_min": 0.0, "learning_starts": 256}
"""The seed write-up's values where the defaults differ: ``Config(**SEED_HYPERPARAMETERS)``.
It learned once the buffer held one batch (512 transitions: 256 env steps)."""


def _fail(field: str, value, why: str):
    raise ValueError(f"Config.{field}={value!r}: {why}")


def check_count(flag: str, value, low: int = 1) -> None:
    """Refuses a CLI count below ``low`` (or not an int), naming the flag: 0 is never read as
    "not given", which is None."""
    if not isinstance(value, int) or isinstance(value, bool) or value < low:
        raise ValueError(f"{flag}={value!r}: must be an integer >= {low}")


def validate(c: Config) -> None:
    """Raises ValueError naming the first bad field."""
    ints = {
        "total_steps": 1, "num_envs": 1, "batch_size": 1, "buffer_size": 1, "learning_starts": 0,
        "updates_per_step": 1, "update_every": 1, "max_episode_steps": 1, "chunk_steps": 1,
    }
    for name, low in ints.items():
        v = getattr(c, name)
        if not isinstance(v, int) or isinstance(v, bool):
            _fail(name, v, "must be an int")
        if v < low:
            _fail(name, v, f"must be >= {low}")
    for name in ("gamma", "lr_actor", "lr_critic", "weight_decay", "tau", "grad_clip", "ou_theta",
                 "ou_sigma", "noise_decay", "noise_min"):
        v = getattr(c, name)
        if not isinstance(v, (int, float)) or isinstance(v, bool) or not math.isfinite(v):
            _fail(name, v, "must be a finite number")
    if not 0.0 <= c.gamma <= 1.0:
        _fail("gamma", c.gamma, "must be in [0, 1]")
    for name in ("lr_actor", "lr_critic"):
        if getattr(c, name) <= 0:
            _fail(name, getattr(c, name), "must be > 0")
    if not 0.0 < c.tau <= 1.0:
        _fail("tau", c.tau, "must be in (0, 1]")
    for name in ("weight_decay", "grad_clip", "ou_theta", "ou_sigma", "noise_min"):
        if getattr(c, name) < 0:
            _fail(name, getattr(c, name), "must be >= 0")
    if c.ou_theta > 1.0:
        _fail("ou_theta", c.ou_theta, "must be <= 1 (a per-step mean reversion)")
    if not 0.0 < c.noise_decay <= 1.0:
        _fail("noise_decay", c.noise_decay, "must be in (0, 1]")
    if c.noise_min > 1.0:
        _fail("noise_min", c.noise_min, "must be <= 1 (a fraction of the initial scale)")
    if not isinstance(c.hidden, tuple) or not c.hidden or not all(isinstance(h, int) and not isinstance(h, bool) and h > 0 for h in c.hidden):
        _fail("hidden", c.hidden, "must be a non-empty tuple of positive ints")
    if c.norm not in NORMS:
        _fail("norm", c.norm, f"unknown choice; expected one of {NORMS}")
    if c.noise not in NOISES:
        _fail("noise", c.noise, f"unknown choice; expected one of {NOISES}")
    if not isinstance(c.ball_velocity_bug, bool):
        _fail("ball_velocity_bug", c.ball_velocity_bug, "must be a bool")
    if c.batch_size > c.buffer_size:
        _fail("batch_size", c.batch_size, f"exceeds buffer_size={c.buffer_size}")
    if 2 * c.num_envs > c.buffer_size:
        _fail("buffer_size", c.buffer_size, f"cannot hold one env step of {c.num_envs} envs x 2 agents")


def replay_bytes(c: Config) -> int:
    """Memory of one seed's replay buffer: obs, next_obs (24 each), action (2), reward and the
    two flags, float32."""
    return c.buffer_size * (24 + 24 + 2 + 1 + 2) * 4
