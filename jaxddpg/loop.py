"""The training loop: acting, noise, replay, updates and episode bookkeeping in one lax.scan.

``make_train(config)`` returns ``train(key, hyper=None) -> (carry, log)``, pure and jittable;
``jax.vmap(train)(keys)`` runs independent seeds (they never share data or gradients).
``make_chunks(config)`` exposes the same step as ``init`` and ``run(carry, hyper, length)`` so
a thin Python loop can run it in chunks; running chunks back to back gives exactly the
numbers of one long scan.
"""
from __future__ import annotations

from typing import Callable, NamedTuple

import jax
import jax.numpy as jnp
from flax import struct

from envs import make_vec_env
from jaxddpg import noise, replay
from jaxddpg.config import Config
from jaxddpg.ddpg import Hyper, Learner, act, init_learner, update

WINDOW = 100
SOLVED_AT = 0.5  # float32 sums of 0.1s can land just under: both checks allow 1e-6


@struct.dataclass
class Carry:
    """Everything one seed's run needs between env steps.

    env_state: the auto-reset env batch (num_envs); noise: (num_envs, 2, 2);
    recent: (100,) the last episode scores (ring); episodes, step, solved_episode (-1 until
    solved: the 1-based index of the last episode of the first 100-episode window averaging
    >= 0.5); diverged_step (-1, or the env step whose update first gave a NaN or Inf: the
    learner is then frozen at its last finite state, so the run cannot spread NaNs)."""

    learner: Learner
    replay: replay.Replay
    env_state: object
    noise: jax.Array
    key: jax.Array
    step: jax.Array
    episodes: jax.Array
    recent: jax.Array
    solved_episode: jax.Array
    diverged_step: jax.Array


def _finite(tree) -> jax.Array:
    return jnp.all(jnp.stack([jnp.all(jnp.isfinite(x)) for x in jax.tree.leaves(tree)]))


class StepLog(NamedTuple):
    """What each env step returns from the scan (a leading time axis once scanned).

    done, score (the Udacity score: max over agents of the episode return), length:
    (num_envs,) for the episodes that ended this step; avg100: the moving average after it;
    updated: whether a gradient update ran; losses and Q statistics of the last update."""

    done: jax.Array
    score: jax.Array
    length: jax.Array
    avg100: jax.Array
    updated: jax.Array
    critic_loss: jax.Array
    actor_loss: jax.Array
    q_mean: jax.Array
    q_max: jax.Array
    q_min: jax.Array


class Chunks(NamedTuple):
    init: Callable
    run: Callable


def record_episodes(recent, episodes, solved, done, score):
    """Pushes the episodes that ended this step into the 100-score ring, in env order.

    Vectorised over envs (no Python loop, so the traced step does not grow with num_envs):
    the k-th episode to end this step is episode ``episodes + k``; its 100-episode window sum
    is the ring's sum plus the running sum of (new score - the score that leaves the window).
    recent: (100,) the ring; episodes, solved: int32 counts; done, score: (num_envs,).
    Returns (recent, episodes, solved, the 100-episode average)."""
    n_envs = done.shape[0]
    ended = done > 0
    rank = jnp.cumsum(ended.astype(jnp.int32)) - 1  # order among this step's episodes
    count = jnp.sum(ended.astype(jnp.int32))
    new = jnp.zeros((n_envs,), jnp.float32).at[jnp.where(ended, rank, n_envs)].set(score, mode="drop")
    k = jnp.arange(n_envs)
    valid = k < count
    index = episodes + k  # 0-based episode numbers of this step's episodes
    leaving = jnp.where(k >= WINDOW, new[jnp.maximum(k - WINDOW, 0)], recent[index % WINDOW])
    window = jnp.sum(recent) + jnp.cumsum(jnp.where(valid, new - leaving, 0.0))
    hit = valid & (index + 1 >= WINDOW) & (window / WINDOW >= SOLVED_AT - 1e-6)
    solved = jnp.where((solved < 0) & jnp.any(hit), episodes + jnp.argmax(hit) + 1, solved)
    # Only the last WINDOW of this step's episodes survive in the ring: each slot written once.
    keep = valid & (k >= count - WINDOW)
    recent = recent.at[jnp.where(keep, index % WINDOW, WINDOW)].set(new, mode="drop")
    episodes = episodes + count
    avg = jnp.sum(recent) / jnp.maximum(jnp.minimum(episodes, WINDOW), 1)
    return recent, episodes, solved, avg


def make_chunks(c: Config) -> Chunks:
    env = make_vec_env(c.num_envs, ball_velocity_bug=c.ball_velocity_bug, max_steps=c.max_episode_steps)
    process = noise.PROCESSES[c.noise]
    zero_metrics = {k: jnp.float32(0.0) for k in ("critic_loss", "actor_loss", "q_mean", "q_max", "q_min")}

    def init(key: jax.Array, hyper: Hyper | None = None) -> Carry:
        del hyper  # nothing at init depends on traced hyperparameters
        k_learner, k_env, k_run = jax.random.split(key, 3)
        return Carry(
            learner=init_learner(k_learner, c),
            replay=replay.init(c.buffer_size),
            env_state=env.reset(k_env),
            noise=jnp.zeros((c.num_envs, 2, 2), jnp.float32),
            key=k_run,
            step=jnp.int32(0),
            episodes=jnp.int32(0),
            recent=jnp.zeros((WINDOW,), jnp.float32),
            solved_episode=jnp.int32(-1),
            diverged_step=jnp.int32(-1),
        )

    def env_step(carry: Carry, hyper: Hyper) -> tuple[Carry, StepLog]:
        key, k_noise, k_random, k_update = jax.random.split(carry.key, 4)
        state = carry.env_state
        scale = noise.scale(carry.step, hyper.noise_decay, hyper.noise_min)
        x = process(carry.noise, k_noise, hyper.ou_theta, hyper.ou_sigma * scale)
        policy = jnp.clip(act(carry.learner, state.obs, c) + x, -1.0, 1.0)
        # Warm-up: uniform random actions fill the buffer before the first update.
        uniform = jax.random.uniform(k_random, policy.shape, minval=-1.0, maxval=1.0)
        action = jnp.where(carry.step < c.learning_starts, uniform, policy)
        nxt = env.step(state, action)

        flat = lambda a: a.reshape((2 * c.num_envs,) + a.shape[2:])
        per_agent = lambda f: jnp.repeat(f, 2)
        buf = replay.add(carry.replay, replay.Transitions(
            obs=flat(state.obs),
            action=flat(action),
            reward=flat(nxt.reward),
            next_obs=flat(nxt.info["final_obs"]),
            terminated=per_agent(nxt.info["terminated"]),
            truncated=per_agent(nxt.info["truncation"]),
        ))

        def learn(learner):
            def one(learner, k):
                return update(learner, replay.sample(buf, k, c.batch_size), hyper, c)

            new, metrics = jax.lax.scan(one, learner, jax.random.split(k_update, c.updates_per_step))
            ok = _finite((new, metrics))
            keep = lambda n, o: jnp.where(ok, n, o)
            return jax.tree.map(keep, new, learner), jax.tree.map(lambda m: keep(m[-1], 0.0), metrics), ok

        learning = (carry.step + 1 >= c.learning_starts) & (carry.diverged_step < 0) & ((carry.step + 1) % c.update_every == 0)
        learner, metrics, ok = jax.lax.cond(learning, learn, lambda l: (l, zero_metrics, jnp.bool_(True)), carry.learner)

        done = nxt.done
        score = jnp.max(nxt.info["final_returns"], axis=-1)
        recent, episodes, solved, avg = record_episodes(carry.recent, carry.episodes, carry.solved_episode, done, score)
        new = Carry(
            learner=learner,
            replay=buf,
            env_state=nxt,
            noise=noise.reset_where(x, done),
            key=key,
            step=carry.step + 1,
            episodes=episodes,
            recent=recent,
            solved_episode=solved,
            diverged_step=jnp.where(ok, carry.diverged_step, carry.step),
        )
        log = StepLog(done=done > 0, score=score, length=nxt.info["final_steps"], avg100=avg, updated=learning & ok, **metrics)
        return new, log

    def run(carry: Carry, hyper: Hyper | None, length: int) -> tuple[Carry, StepLog]:
        hyper = Hyper.from_config(c) if hyper is None else hyper
        return jax.lax.scan(lambda cr, _: env_step(cr, hyper), carry, None, length=length)

    return Chunks(init=init, run=run)


def make_train(c: Config) -> Callable:
    """``train(key, hyper=None) -> (carry, log)`` over ``c.total_steps`` env steps."""
    chunks = make_chunks(c)

    def train(key: jax.Array, hyper: Hyper | None = None):
        return chunks.run(chunks.init(key, hyper), hyper, c.total_steps)

    return train
