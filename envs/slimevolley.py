"""Slime Volleyball (hardmaru's slimevolleygym, in evojax's pure-JAX port) through the
multi-agent Env contract of ``envs.registry``.

Two slimes, one each side of a fence, keep a ball off their own ground; a point won pays the
winner +1 and the loser -1, and a game ends when one side has lost 5 points (a true
termination) or after 3000 steps (a truncation), as slimevolleygym's ``SlimeVolleyEnv``
ends it, so an episode's return is slimevolleygym's score, in [-5, 5]. Each seat observes 12
floats from its own side (its position and velocity, the ball's, the opponent's; divided by
10), and presses three buttons (forward, backward, jump), each pressed where its action
entry is > 0, as evojax and slimevolleygym read them.

The right seat is agent 0. With ``seats=1`` the left seat is evojax's built-in policy (the
120-parameter RNN of otoro.net that slimevolleygym's table is scored against); with
``seats=2`` the learner plays both, the left seat as agent 1, paid the negated reward, and
``seat_builtin`` hands either seat of a game to the built-in policy (``jaxddpg.league``). The
game itself is evojax's (``evojax.task.slimevolley``), stepped as evojax's ``SlimeVolley``
task with ``test=True`` steps it, key splits included; where it departs from
slimevolleygym: docs/fidelity.md. Needs the ``evojax`` extra (``pip install
"jaxddpg[evojax]"``).
"""
from __future__ import annotations

import jax
import jax.numpy as jnp
from flax import struct

from envs.tennis import Env, State, positive_steps

MAX_STEPS = 3000
"""slimevolleygym's ``t_limit``."""


def _game():
    try:
        from evojax.task import slimevolley
    except ImportError as e:
        raise ImportError(f"the evojax/slimevolley envs need evojax and OpenCV: pip install 'jaxddpg[evojax]' ({e})") from e
    return slimevolley


@struct.dataclass
class SlimeState:
    game: object  # evojax's GameState
    key: jax.Array


class SlimeVolley(Env):
    """``seats`` (1 or 2) learner-controlled slimes: ``obs`` (seats, 12), ``action`` (seats, 3)."""

    def __init__(self, seats: int = 1, max_steps: int = MAX_STEPS):
        if seats not in (1, 2):
            raise ValueError(f"seats must be 1 (against the built-in policy) or 2 (both seats learn), got {seats!r}")
        self._sv = _game()
        self.num_agents = seats
        self.max_steps = positive_steps(max_steps)

    def _obs(self, g) -> jax.Array:
        """From an evojax ``Game``: each seat's view, the right seat's first."""
        seats = (g.agent_right, g.agent_left)[: self.num_agents]
        return jnp.stack([s.getObservation() for s in seats]).astype(jnp.float32)

    def reset(self, rng: jax.Array) -> State:
        key, k_game = jax.random.split(rng)  # as evojax's reset_fn
        game = self._sv.get_init_game_state_fn(k_game)
        floats = ("x", "y", "r", "vx", "vy", "desired_vx", "desired_vy")  # evojax starts some of them as ints
        game = game.replace(**{side: getattr(game, side).replace(**{f: jnp.float32(getattr(getattr(game, side), f)) for f in floats})
                               for side in ("agent_left", "agent_right")},
                            action_right_flag=jnp.int32(1), action_left_flag=jnp.int32(self.num_agents - 1))
        zero, agents = jnp.float32(0.0), jnp.zeros((self.num_agents,), jnp.float32)
        info = {"terminated": zero, "truncation": zero, "returns": agents, "steps": jnp.int32(0)}
        return State(pipeline_state=SlimeState(game, key), obs=self._obs(self._sv.Game(game)), reward=agents, done=zero, info=info)

    def step(self, state: State, action: jax.Array) -> State:
        action = jnp.asarray(action, jnp.float32)
        if action.shape != (self.num_agents, self.action_size):
            raise ValueError(f"action must have shape ({self.num_agents}, {self.action_size}) per env, got {action.shape}")
        action = jnp.where(jnp.isnan(action), 0.0, action)
        key, k_serve = jax.random.split(state.pipeline_state.key)  # as evojax's step_fn
        game = state.pipeline_state.game.replace(action_right=action[0])
        if self.num_agents == 2:
            game = game.replace(action_left=action[1])
        g = self._sv.Game(game)
        g.setAction()  # a seat whose flag is 0 plays the built-in policy instead
        result = g.step()  # +1: the right seat won the point, -1: the left seat did
        obs = self._obs(g)  # before the next serve, as evojax observes it
        game = self._sv.update_state_for_new_match(g.getGameState(), result, k_serve)
        reward = (result * jnp.array([1.0, -1.0])[: self.num_agents]).astype(jnp.float32)
        steps = state.info["steps"] + 1
        terminated = self._sv.detect_done(game).astype(jnp.float32)
        truncation = (steps >= self.max_steps).astype(jnp.float32) * (1.0 - terminated)
        info = dict(state.info)
        info.update(terminated=terminated, truncation=truncation, returns=state.info["returns"] + reward, steps=steps)
        return state.replace(pipeline_state=SlimeState(game, key), obs=obs, reward=reward,
                             done=jnp.maximum(terminated, truncation), info=info)

    def seat_builtin(self, state: State, seats: jax.Array) -> State:
        """The game of ``state`` with the built-in policy playing each seat where ``seats``
        ((2,) bool: right, left) is True, from the next step on (its actions for that seat
        are then ignored); the flags hold until the env resets."""
        flags = 1 - jnp.asarray(seats, jnp.int32)
        game = state.pipeline_state.game.replace(action_right_flag=flags[0], action_left_flag=flags[1])
        return state.replace(pipeline_state=state.pipeline_state.replace(game=game))

    @property
    def observation_size(self) -> int:
        return 12

    @property
    def action_size(self) -> int:
        """Per seat: forward, backward, jump."""
        return 3

    @property
    def backend(self) -> str:
        return "jax"
