"""The training loop: acting, replay, updates and episode bookkeeping in one lax.scan.

It takes an agent (``jaxddpg.agents``) and a multi-agent env (``envs.registry``) and holds
nothing algorithm- or env-specific: shapes come from the env, the score and solve rule from
its task.

``make_train(config)`` returns ``train(key, hyper=None) -> (carry, log)``, pure and jittable;
``jax.vmap(train)(keys)`` runs independent seeds (they never share data or gradients).
``make_chunks(config)`` exposes the same step as ``init`` and ``run(carry, hyper, length)`` so
a thin Python loop can run it in chunks; running chunks back to back gives exactly the
numbers of one long scan.
"""
from __future__ import annotations

import dataclasses
from functools import cache
from typing import Any, Callable, NamedTuple

import chex
import jax
import jax.numpy as jnp
from flax import struct

from envs import make_vec_env
from envs.registry import ENVS, Task
from envs.registry import make as make_env
from jaxddpg import greedy, replay, selfplay
from jaxddpg.agents import AGENTS, Agent, Spec
from jaxddpg.config import Config


EVAL_STREAM = 0x5EED  # folded into a run's key for its greedy episodes


@struct.dataclass
class Carry:
    """Everything one seed's run needs between env steps.

    agent: the algorithm's state (networks, optimisers, exploration noise); env_state: the
    auto-reset env batch (num_envs); recent: (window,) the last episode scores (ring);
    episodes, step, solved_episode (-1 until solved: the 1-based index of the last episode of
    the first window averaging >= the task's target); diverged_step (-1, or the env step
    whose update first gave a NaN or Inf metric, loss or gradient: the agent is then frozen
    at its last finite state, so the run cannot spread NaNs); pool: the past selves of a
    self-play run (``jaxddpg.selfplay``; empty otherwise)."""

    agent: Any
    replay: replay.Replay
    env_state: object
    key: jax.Array
    step: jax.Array
    episodes: jax.Array
    recent: jax.Array
    solved_episode: jax.Array
    diverged_step: jax.Array
    pool: Any = ()


def _finite(tree) -> jax.Array:
    return jnp.all(jnp.stack([jnp.all(jnp.isfinite(x)) for x in jax.tree.leaves(tree)]))


class StepLog(NamedTuple):
    """What each env step returns from the scan (a leading time axis once scanned).

    done, score (the task's episode score, e.g. Tennis's max over agents of the episode
    return), length: (num_envs,) and returns (num_envs, agents), each agent's episode return,
    for the episodes that ended this step; avg100: the moving
    average after it; updated: whether a gradient update ran; metrics: the last update's
    (the algorithm's losses and Q statistics; per agent for per-agent learners)."""

    done: jax.Array
    score: jax.Array
    length: jax.Array
    returns: jax.Array
    avg100: jax.Array
    updated: jax.Array
    metrics: dict


class Chunks(NamedTuple):
    """init(key, hyper=None) -> carry; run(carry, hyper, length, end=None, stop_when_solved=None)
    -> (carry, log); evaluate(carry) -> the mean score of ``eval_episodes`` noise-free episodes."""

    init: Callable
    run: Callable
    evaluate: Callable


def record_episodes(recent, episodes, solved, done, score, task: Task):
    """Pushes the episodes that ended this step into the score ring, in env order.

    Vectorised over envs (no Python loop, so the traced step does not grow with num_envs):
    the k-th episode to end this step is episode ``episodes + k``; its window sum is the
    ring's sum plus the running sum of (new score - the score that leaves the window).
    recent: (window,) the ring; episodes, solved: int32 counts; done, score: (num_envs,).
    Returns (recent, episodes, solved, the window average)."""
    window = task.window
    n_envs = done.shape[0]
    ended = done > 0
    rank = jnp.cumsum(ended.astype(jnp.int32)) - 1  # order among this step's episodes
    count = jnp.sum(ended.astype(jnp.int32))
    new = jnp.zeros((n_envs,), jnp.float32).at[jnp.where(ended, rank, n_envs)].set(score, mode="drop")
    k = jnp.arange(n_envs)
    valid = k < count
    index = episodes + k  # 0-based episode numbers of this step's episodes
    if task.target is not None:
        leaving = jnp.where(k >= window, new[jnp.maximum(k - window, 0)], recent[index % window])
        total = jnp.sum(recent) + jnp.cumsum(jnp.where(valid, new - leaving, 0.0))
        hit = valid & (index + 1 >= window) & (total / window >= task.target - 1e-6)  # float sums of 0.1s: 1e-6
        solved = jnp.where((solved < 0) & jnp.any(hit), episodes + jnp.argmax(hit) + 1, solved)
    # Only the last `window` of this step's episodes survive in the ring: each slot written once.
    keep = valid & (k >= count - window)
    recent = recent.at[jnp.where(keep, index % window, window)].set(new, mode="drop")
    episodes = episodes + count
    return recent, episodes, solved, window_average(recent, episodes)


def task_of(c: Config, task: Task | None = None) -> Task:
    """The task a run of ``c`` is scored and solved by: ``task`` (default: its env's), with
    ``c.solve_metric`` as the score rule where set."""
    task = task if task is not None else ENVS[c.env].task
    return task if c.solve_metric is None else dataclasses.replace(task, score=c.solve_metric)


def window_average(recent: jax.Array, episodes: jax.Array) -> jax.Array:
    """The mean of the score ring ``recent`` (window,) after ``episodes`` episodes."""
    return jnp.sum(recent) / jnp.maximum(jnp.minimum(episodes, recent.shape[0]), 1)


def spec_of(env, num_envs: int) -> Spec:
    return Spec(num_agents=env.num_agents, obs_size=env.observation_size, action_size=env.action_size, num_envs=num_envs)


class Parts(NamedTuple):
    env: Any
    task: Task
    spec: Spec
    agent: Agent


def build(c: Config, agent: Agent | None = None, env=None, task: Task | None = None) -> Parts:
    """The env (one, unbatched), task, spec and agent of ``c``: those ``c`` names
    (``c.env``, ``c.algorithm``) unless given."""
    env = env if env is not None else make_env(c.env, c.max_episode_steps, **{o: getattr(c, o) for o in ENVS[c.env].options})
    task = task_of(c, task)
    spec = spec_of(env, c.num_envs)
    return Parts(env, task, spec, agent if agent is not None else AGENTS[c.algorithm](c, spec))


def make_chunks(c: Config, agent: Agent | None = None, env=None, task: Task | None = None) -> Chunks:
    """The scanned training step of ``c`` with the parts ``build`` gives."""
    env, task, spec, agent = build(c, agent, env, task)
    vec = make_vec_env(c.num_envs, env)
    prioritized = c.replay == "prioritized"

    def init(key: jax.Array, hyper=None) -> Carry:
        del hyper  # nothing at init depends on traced hyperparameters
        k_agent, k_env, k_run = jax.random.split(key, 3)
        agent_state = agent.init(k_agent)
        pool = selfplay.init(agent.export(agent_state)["actor"], c.pool_window, c.num_envs) if c.opponent == "pool" else ()
        return Carry(
            agent=agent_state,
            replay=empty_replay(c, spec, agent),
            env_state=vec.reset(k_env),
            key=k_run,
            step=jnp.int32(0),
            episodes=jnp.int32(0),
            recent=jnp.zeros((task.window,), jnp.float32),
            solved_episode=jnp.int32(-1),
            diverged_step=jnp.int32(-1),
            pool=pool,
        )

    def learn(agent_state, buf, key, hyper, beta):
        """updates_per_step updates. Returns (agent state, metrics, ok, sampled), where
        ``sampled`` holds each update's units and TD errors, (updates_per_step, batch) each,
        with prioritised replay (else None): ``reprioritised`` writes them into the tree."""

        def one(carry, k):
            s, pri = carry
            b = buf.replace(priorities=pri)
            index, weight = replay.draw(b, k, c.batch_size, beta)
            s, metrics, td_error = agent.update(s, replay.gather(b, index), weight, jax.random.fold_in(k, 1), hyper)
            chex.assert_shape(td_error, (c.batch_size,), custom_message="Agent.update's td_error: one per sampled unit")
            if prioritized and c.updates_per_step > 1:  # the next update samples by these priorities (a copy of the tree the cond makes)
                pri = replay.reprioritise(b, index, td_error, hyper.per_alpha, hyper.per_eps).priorities
            return (s, pri), (metrics, (index, td_error) if prioritized else None)

        (new, _), (metrics, sampled) = jax.lax.scan(one, (agent_state, buf.priorities), jax.random.split(key, c.updates_per_step))
        ok = _finite(metrics)  # the learners' losses read NaN when a gradient is not finite
        keep = lambda n, o: jnp.where(ok, n, o)
        return jax.tree.map(keep, new, agent_state), jax.tree.map(lambda m: keep(m[-1], 0.0), metrics), ok, sampled

    def reprioritised(buf: replay.Replay, sampled, hyper, learning) -> replay.Replay:
        """``buf`` with the priorities of the units each update sampled refreshed from its TD
        errors, in update order. It runs outside the ``cond`` that gates the updates: XLA
        copies a tree that a ``cond`` writes (8 MB each way an env step at the default
        buffer), and writing a skipped step's units back unchanged leaves the tree as it was."""
        def write(b, x):
            return replay.reprioritise(b, *x, hyper.per_alpha, hyper.per_eps, learning), None

        return jax.lax.scan(write, buf, sampled)[0]

    def learning_hyper(carry: Carry, hyper):
        """hyper with the tau schedule applied (tau_early while the average is low), where
        the algorithm has targets to move."""
        if not hasattr(hyper, "tau"):
            return hyper
        low = (hyper.tau_early > 0) & (window_average(carry.recent, carry.episodes) < hyper.tau_early_below)
        return hyper._replace(tau=jnp.where(low, hyper.tau_early, hyper.tau))

    def env_step(carry: Carry, hyper, horizon) -> tuple[Carry, StepLog]:
        """One env step of every env, then the updates; ``horizon``: the env step at which
        prioritised replay's importance exponent reaches 1 (the run's budget)."""
        key, k_noise, k_random, k_update = jax.random.split(carry.key, 4)
        state = carry.env_state
        first = state.info["steps"] == 0
        policy, agent_state = agent.act(carry.agent, state.obs, first, k_noise, hyper, True)
        chex.assert_shape(policy, (c.num_envs, spec.num_agents, spec.action_size),
                          custom_message="Agent.act's actions: (envs, agents, action_size)")
        pool = carry.pool
        if c.opponent == "pool":  # its own stream: the other draws stay those of a run without a pool
            pool = selfplay.draw(pool, first, carry.step, jax.random.fold_in(k_random, 1), hyper)
            policy = selfplay.seat_actions(pool, agent.policy, state.obs, policy)
        if c.opponent == "builtin":
            state = builtin_seat(env)(state)
        # Warm-up: uniform random actions fill the buffer before the first update.
        uniform = jax.random.uniform(k_random, policy.shape, minval=-1.0, maxval=1.0)
        action = jnp.where(carry.step < c.learning_starts, uniform, policy)
        nxt = vec.step(state, action)
        rows = replay.Transitions(obs=state.obs, action=action, reward=nxt.reward, next_obs=nxt.info["final_obs"],
                                  terminated=nxt.info["terminated"], truncated=nxt.info["truncation"])
        if c.opponent == "learner":
            buf = replay.add(carry.replay, rows)
        else:  # seat 1's row kept while the learner plays it
            itself = pool.opponent == selfplay.LATEST if c.opponent == "pool" else jnp.zeros((c.num_envs,), bool)
            buf = replay.add(carry.replay, selfplay.seat_rows(rows), jnp.concatenate([jnp.ones((c.num_envs,), bool), itself]))

        learning = (carry.step + 1 >= c.learning_starts) & (carry.diverged_step < 0) & ((carry.step + 1) % c.update_every == 0)
        h = learning_hyper(carry, hyper)
        beta = hyper.per_beta + (1.0 - hyper.per_beta) * jnp.minimum(carry.step / horizon, 1.0) if prioritized else None
        update = lambda s: learn(s, buf, k_update, h, beta)
        _, metrics, _, sampled = jax.tree.map(lambda m: jnp.zeros(m.shape, m.dtype), jax.eval_shape(update, agent_state))
        agent_state, metrics, ok, sampled = jax.lax.cond(learning, update, lambda s: (s, metrics, jnp.bool_(True), sampled), agent_state)
        if prioritized:
            buf = reprioritised(buf, sampled, h, learning)
        done = nxt.done
        if c.opponent == "pool":
            pool = selfplay.after_step(pool, agent.export(agent_state)["actor"], carry.step, done, nxt.info["final_returns"], hyper)
            metrics = dict(metrics, elo=pool.rating)
        score = task.episode_score(nxt.info["final_returns"])
        recent, episodes, solved, avg = record_episodes(carry.recent, carry.episodes, carry.solved_episode, done, score, task)
        new = Carry(
            agent=agent_state,
            replay=buf,
            env_state=nxt,
            key=key,
            step=carry.step + 1,
            episodes=episodes,
            recent=recent,
            solved_episode=solved,
            diverged_step=jnp.where(ok, carry.diverged_step, carry.step),
            pool=pool,
        )
        log = StepLog(done=done > 0, score=score, length=nxt.info["final_steps"], returns=nxt.info["final_returns"], avg100=avg,
                      updated=learning & ok, metrics=metrics)
        return new, log

    def run(carry: Carry, hyper, length: int, end=None, stop_when_solved=None) -> tuple[Carry, StepLog]:
        """``length`` env steps from ``carry``. With ``end`` (int32, an env step) or
        ``stop_when_solved`` (bool), both traced, the run stops stepping at step ``end`` or
        after the step in which it solved: the steps left skip it (a ``lax.cond``: they cost
        next to nothing), leave the carry unchanged and log zeros. So one compiled chunk
        serves every budget and the log of a stopped run ends exactly where it stopped."""
        hyper = c.hyper() if hyper is None else hyper
        horizon = jnp.float32(c.total_steps if end is None else end)
        if end is None and stop_when_solved is None:
            return jax.lax.scan(lambda cr, _: env_step(cr, hyper, horizon), carry, None, length=length)
        end = jnp.int32(jnp.iinfo(jnp.int32).max) if end is None else end
        stop = jnp.bool_(False) if stop_when_solved is None else stop_when_solved
        blank = jax.tree.map(lambda x: jnp.zeros(x.shape, x.dtype), jax.eval_shape(env_step, carry, hyper, horizon)[1])

        def guarded(cr: Carry, _):
            active = (cr.step < end) & ~(stop & (cr.solved_episode >= 0))
            return jax.lax.cond(active, lambda x: env_step(x, hyper, horizon), lambda x: (x, blank), cr)

        return jax.lax.scan(guarded, carry, None, length=length)

    def evaluate(carry: Carry) -> jax.Array:
        if c.eval_episodes == 0:
            return jnp.float32(jnp.nan)
        actor = agent.export(carry.agent)["actor"]
        keys = jax.random.split(jax.random.fold_in(carry.key, EVAL_STREAM), c.eval_episodes)  # the training stream is untouched
        return jnp.mean(greedy.play(env, task, lambda obs: agent.policy(actor, obs), keys, greedy_start(c, env))[0])

    return Chunks(init=init, run=run, evaluate=evaluate)


def greedy_start(c: Config, env) -> Callable | None:
    """The start hook of ``c``'s greedy episodes (``greedy.play``): on a two-seat game with a
    built-in policy, that policy takes seat 1, so the learner's greedy score is an absolute
    one, whoever it trained against; None elsewhere."""
    return builtin_seat(env) if ENVS[c.env].builtin else None


def builtin_seat(env) -> Callable:
    """Env states (envs, ...) -> the same with the env's built-in policy in seat 1."""
    return lambda states: jax.vmap(env.seat_builtin, in_axes=(0, None))(states, jnp.array([False, True]))


def make_train(c: Config, agent: Agent | None = None, env=None, task: Task | None = None) -> Callable:
    """``train(key, hyper=None) -> (carry, log)`` over ``c.total_steps`` env steps."""
    chunks = make_chunks(c, agent, env, task)

    def train(key: jax.Array, hyper=None):
        return chunks.run(chunks.init(key, hyper), hyper, c.total_steps)

    return train


def empty_replay(c: Config, spec: Spec, agent: Agent) -> replay.Replay:
    """The empty replay buffer a run of ``c`` starts with."""
    if c.opponent != "learner":  # one row per seat (``make_chunks``)
        return replay.init(c.buffer_size, 1, spec.obs_size, spec.action_size, agent.unit, c.replay == "prioritized")
    rows = c.buffer_size // spec.num_agents
    return replay.init(rows, spec.num_agents, spec.obs_size, spec.action_size, agent.unit, c.replay == "prioritized")


@cache
def replay_bytes(c: Config) -> int:
    """Memory of one seed's replay buffer, from its shapes (``jax.eval_shape`` of the buffer
    alone: nothing allocated, and no trace of the networks or the env; kept per config, as
    the CLIs ask for it several times before training)."""
    _, _, spec, agent = build(c)
    return sum(x.size * x.dtype.itemsize for x in jax.tree.leaves(jax.eval_shape(lambda: empty_replay(c, spec, agent))))
