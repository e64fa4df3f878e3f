"""The Unity ML-Agents v0.4 "Tennis" task (the Udacity DRLND build) as a pure JAX environment.

Every published Tennis result was obtained on that Unity build; this module reproduces its
rules exactly and its physics closely, so scores are comparable (sources, decisions and
validation: ``docs/fidelity.md``).

Exact (read from the C# scripts, prefab and project settings):
  * 1 env step = 5 physics sub-steps of 0.02 s, the action repeated on each; gravity -9.81.
  * Racket control: ``vx := 30*a0`` (mirrored for B), jump ``vy := 7`` when ``a1 > 0.5`` and
    ``y < -1.5`` (a height test, so it re-arms on the first rising sub-steps), the court-half
    teleport (A: ``x > -1 -> x = -1``), actions clipped to [-1, 1].
  * Geometry: the tilted 1.1 x 1.875 racket box at 55 deg with its (-0.2868, -0.4096) offset,
    ball radius 0.5 and mass 0.75, racket mass 4, floors, net, back walls, the over-net trigger.
  * The ball's velocity components are clipped to +-9 before each sub-step's integration.
  * Rewards and episode end (``HitWall.cs``): +0.1 when the ball leaves the over-net plane,
    credited through ``lastAgentHit`` which is then always set to A (the quirk); -0.01 for
    the floor / wall / net rules with ``SetReward(0)`` wiping the other agent's step reward;
    the episode ends on any ball contact with a floor, wall or the net, or after 1000 steps.
  * Observations: 8 floats per agent in its own mirrored frame, 3-frame stack oldest first,
    zeroed at reset; the v0.4 bug where entries 6-7 repeat the racket's own velocity is the
    default (``ball_velocity_bug=True``), the v0.7+ fix is an option.
  * Reset: MatchReset + AgentReset every episode (a fresh random serve).

Approximated (PhysX's iterative solver cannot be reproduced bit for bit; the aim is
statistical agreement):
  * Contacts are resolved once per sub-step after semi-implicit Euler integration: a two-body
    normal impulse between ball and racket (restitution 1, frictionless, no bounce below a
    2 m/s normal speed), then the ball is projected out of the racket box.  PhysX instead
    solves speculative contacts over 12 iterations with penetration recovery.
  * Racket contacts with floor, walls and net are inelastic position clamps, applied before
    the ball contact; a racket pressed into one of them takes no impulse along that axis.  Because the
    racket cannot rotate, its extreme corners against those axis-aligned faces are exact
    (rest y -1.8522, leftmost x -10.8998); the net is a wall for the racket, whereas PhysX's
    discrete detection can let a 30 m/s racket overlap the 0.1 m net.
  * Every ball contact with a floor, wall or the net is terminal, so those bounces are never
    simulated: the episode ends at the first touch and sub-stepping stops there (Unity keeps
    stepping the re-spawned ball for up to 4 sub-steps; nothing in them can give a reward).
  * When several terminal colliders are touched in one sub-step, the net is charged first,
    then the floor, then the walls (Unity would fire every callback).
"""
from __future__ import annotations

import contextlib
import io
import math
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
from flax import struct

with contextlib.redirect_stdout(io.StringIO()):  # mujoco's optional-warp import prints to stdout
    from brax.envs.base import Env, State, Wrapper
    from brax.envs.wrappers.training import VmapWrapper

# --- physics constants (docs/fidelity.md) -----------------------------------------------------------
DT = 0.02
SUBSTEPS = 5
GRAVITY = -9.81
BALL_RADIUS = 0.5
BALL_MASS = 0.75
RACKET_MASS = 4.0
BALL_SPEED_CLIP = 9.0
BOUNCE_THRESHOLD = 2.0
RACKET_SPEED = 30.0
JUMP_SPEED = 7.0
JUMP_MAX_Y = -1.5
HALF_COURT_LIMIT = -1.0  # in the agent's mirrored frame

# --- geometry (area coordinates) -----------------------------------------------------------
FLOOR_TOP = -3.25
NET_HALF_WIDTH = 0.05
NET_BOTTOM, NET_TOP = -5.0, -1.0
WALL_INNER = 12.27
TRIGGER_BOTTOM, TRIGGER_TOP = -1.0, 9.0

# The racket box, in agent A's frame: its 1.1 side along the face normal NORMAL (55 deg above
# +x), its 1.875 side along FACE; its centre sits 0.5 behind the transform along the normal.
RACKET_ANGLE = math.radians(55.0)
NORMAL = (math.cos(RACKET_ANGLE), math.sin(RACKET_ANGLE))
FACE = (-math.sin(RACKET_ANGLE), math.cos(RACKET_ANGLE))
HALF_NORMAL, HALF_FACE = 0.55, 0.9375
CENTRE_OFFSET = (-0.5 * NORMAL[0], -0.5 * NORMAL[1])
AABB_HALF = (
    HALF_NORMAL * NORMAL[0] + HALF_FACE * abs(FACE[0]),
    HALF_NORMAL * NORMAL[1] + HALF_FACE * abs(FACE[1]),
)
RACKET_MIN_U = -WALL_INNER - CENTRE_OFFSET[0] + AABB_HALF[0]  # -10.8998: the back wall
RACKET_MAX_U = HALF_COURT_LIMIT + DT * RACKET_SPEED  # -0.4: the teleported pose plus one sub-step at 30 m/s
RACKET_REST_Y = FLOOR_TOP - CENTRE_OFFSET[1] + AABB_HALF[1]  # -1.8522: the floor

SERVE_X = (6.0, 8.0)
SERVE_Y = 6.0
AGENT_RESET_Y = -1.5
MAX_STEPS = 1000
HIT_REWARD = 0.1
FAULT_REWARD = -0.01
FRAME_SIZE = 8
STACK = 3

# +1 for agent A, -1 for agent B: each agent sees the court from its own side.
MIRROR = np.array([1.0, -1.0], np.float32)


@struct.dataclass
class TennisPhysics:
    """Everything the dynamics need beyond the observation stack (world coordinates).

    racket_pos, racket_vel: (2, 2) [agent A/B, (x, y)]; ball_pos, ball_vel: (2,);
    last_hit: int32 () in {-1 (nobody since the serve), 0 (A), 1 (B)};
    in_plane: bool (), the ball overlaps the over-net trigger (as the trigger last saw it);
    touching: bool (2,), the ball is in contact with each racket (for OnCollisionEnter);
    kicked: bool (), a racket impulse changed the ball's velocity in the last sub-step, so the
    next one moves it unclamped (PhysX integrates the post-contact velocity before
    TennisArea's next +-9 clamp).
    """

    racket_pos: jax.Array
    racket_vel: jax.Array
    ball_pos: jax.Array
    ball_vel: jax.Array
    last_hit: jax.Array
    in_plane: jax.Array
    touching: jax.Array
    kicked: jax.Array


def serve(rng: jax.Array) -> TennisPhysics:
    """MatchReset + AgentReset: a ball dropped over a random side, rackets at random depths."""
    # One draw of four uniforms: every reset of an auto-reset batch pays for it.
    draw = jax.random.uniform(rng, (4,), jnp.float32)
    side = jnp.where(draw[0] < 0.5, 1.0, -1.0)
    ball_x = side * (SERVE_X[0] + (SERVE_X[1] - SERVE_X[0]) * draw[1])
    agent_u = -(SERVE_X[0] + (SERVE_X[1] - SERVE_X[0]) * draw[2:])
    return TennisPhysics(
        racket_pos=jnp.stack([MIRROR * agent_u, jnp.full((2,), AGENT_RESET_Y)], axis=1),
        racket_vel=jnp.zeros((2, 2), jnp.float32),
        ball_pos=jnp.stack([ball_x, jnp.float32(SERVE_Y)]).astype(jnp.float32),
        ball_vel=jnp.zeros((2,), jnp.float32),
        last_hit=jnp.int32(-1),
        in_plane=jnp.bool_(False),
        touching=jnp.zeros((2,), bool),
        kicked=jnp.bool_(False),
    )


def racket_corners(racket_pos: jax.Array) -> jax.Array:
    """World corners of both racket boxes, (2, 4, 2); for rendering and tests."""
    signs = jnp.array([[1, 1], [1, -1], [-1, -1], [-1, 1]], jnp.float32)
    u = CENTRE_OFFSET[0] + signs[:, 0] * HALF_NORMAL * NORMAL[0] + signs[:, 1] * HALF_FACE * FACE[0]
    y = CENTRE_OFFSET[1] + signs[:, 0] * HALF_NORMAL * NORMAL[1] + signs[:, 1] * HALF_FACE * FACE[1]
    x = racket_pos[:, :1] + MIRROR[:, None] * u[None]
    return jnp.stack([x, racket_pos[:, 1:2] + y[None]], axis=-1)


class _Bodies(NamedTuple):
    """The physics as per-env scalars, so the sub-steps compile to a few fused element-wise
    loops (stacked (2, 2) arrays cost a pass over memory per stack and per reduction).
    Pairs are (agent A, agent B); racket ``u``/``vu`` are in the agent's mirrored frame."""

    u: tuple
    y: tuple
    vu: tuple
    vy: tuple
    bx: jax.Array
    by: jax.Array
    bvx: jax.Array
    bvy: jax.Array
    last_hit: jax.Array
    in_plane: jax.Array
    touching: tuple
    kicked: jax.Array


def _unpack(ps: TennisPhysics) -> _Bodies:
    m = (1.0, -1.0)
    return _Bodies(
        u=tuple(m[i] * ps.racket_pos[i, 0] for i in range(2)),
        y=tuple(ps.racket_pos[i, 1] for i in range(2)),
        vu=tuple(m[i] * ps.racket_vel[i, 0] for i in range(2)),
        vy=tuple(ps.racket_vel[i, 1] for i in range(2)),
        bx=ps.ball_pos[0], by=ps.ball_pos[1], bvx=ps.ball_vel[0], bvy=ps.ball_vel[1],
        last_hit=ps.last_hit, in_plane=ps.in_plane,
        touching=(ps.touching[0], ps.touching[1]), kicked=ps.kicked,
    )


def _pack(b: _Bodies) -> TennisPhysics:
    return TennisPhysics(
        racket_pos=jnp.stack([MIRROR * jnp.stack(b.u), jnp.stack(b.y)], 1),
        racket_vel=jnp.stack([MIRROR * jnp.stack(b.vu), jnp.stack(b.vy)], 1),
        ball_pos=jnp.stack([b.bx, b.by]),
        ball_vel=jnp.stack([b.bvx, b.bvy]),
        last_hit=b.last_hit, in_plane=b.in_plane, touching=jnp.stack(b.touching), kicked=b.kicked,
    )


def box_contact(du, dy, axis_n, axis_f, half_n, half_f, radius):
    """A circle of ``radius`` centred (du, dy) from a box's centre against the box whose unit
    axes are ``axis_n`` and ``axis_f`` (pairs of floats or arrays), with those half sizes.

    Returns the contact normal (n_u, n_y), pointing from the box to the circle, and the depth
    (> 0 when touching)."""
    p_n = du * axis_n[0] + dy * axis_n[1]
    p_f = du * axis_f[0] + dy * axis_f[1]
    e_n = p_n - jnp.clip(p_n, -half_n, half_n)
    e_f = p_f - jnp.clip(p_f, -half_f, half_f)
    dist = jnp.sqrt(e_n**2 + e_f**2)
    outside = dist > 1e-6
    safe = jnp.where(outside, dist, 1.0)
    # Centre inside the box (a fast racket overran the ball): push out through the nearest face.
    gap_n, gap_f = half_n - jnp.abs(p_n), half_f - jnp.abs(p_f)
    through_n = gap_n < gap_f
    l_n = jnp.where(outside, e_n / safe, jnp.where(through_n, jnp.where(p_n >= 0, 1.0, -1.0), 0.0))
    l_f = jnp.where(outside, e_f / safe, jnp.where(through_n, 0.0, jnp.where(p_f >= 0, 1.0, -1.0)))
    depth = jnp.where(outside, radius - dist, radius + jnp.minimum(gap_n, gap_f))
    return l_n * axis_n[0] + l_f * axis_f[0], l_n * axis_n[1] + l_f * axis_f[1], depth


def racket_impulse(ball_vu, ball_vy, vu, vy, n_u, n_y, touching, free_u, free_y):
    """The normal impulse of a ball (mass BALL_MASS) on a racket (RACKET_MASS) along the contact
    normal (n_u, n_y), restitution 1 at BOUNCE_THRESHOLD or more, where a racket pressed into
    the floor or a wall cannot give way along that axis (``free_u``, ``free_y`` False): the
    coupled contact PhysX's solver converges to; 0 unless touching and approaching."""
    v_n = (ball_vu - vu) * n_u + (ball_vy - vy) * n_y
    restitution = jnp.where(-v_n >= BOUNCE_THRESHOLD, 1.0, 0.0)
    inv_mass = 1.0 / BALL_MASS + (jnp.where(free_u, n_u**2, 0.0) + jnp.where(free_y, n_y**2, 0.0)) / RACKET_MASS
    return jnp.where(touching & (v_n < 0), -(1.0 + restitution) * v_n / inv_mass, 0.0)


def _ball_racket_contact(u, y, ball_u, ball_y):
    """Circle vs one racket's oriented box, in the agent's mirrored frame: ``box_contact``."""
    return box_contact(ball_u - (u + CENTRE_OFFSET[0]), ball_y - (y + CENTRE_OFFSET[1]), NORMAL, FACE, HALF_NORMAL, HALF_FACE,
                       BALL_RADIUS)


def _substep(b: _Bodies, action: jax.Array):
    """One 0.02 s physics step. Returns (bodies, +0.1 rewards (A, B), terminal, faulty agent)."""
    m = (1.0, -1.0)
    # The TennisArea ball clamp (skipped right after a racket impulse: PhysX has already moved
    # the ball one step at its post-contact speed), then semi-implicit Euler.
    clamp = lambda v: jnp.where(b.kicked, v, jnp.clip(v, -BALL_SPEED_CLIP, BALL_SPEED_CLIP))
    bvx = clamp(b.bvx)
    bvy = clamp(b.bvy) + GRAVITY * DT
    bx, by = b.bx + DT * bvx, b.by + DT * bvy

    rackets = []
    for i in range(2):
        # AgentAction (every physics step): move, jump on the height test, half-court teleport,
        # then PhysX integrates from the teleported pose (up to x = -0.4 at a0 = 1).
        vu = RACKET_SPEED * action[i, 0]
        jump = (action[i, 1] > 0.5) & (b.y[i] < JUMP_MAX_Y)
        vy = jnp.where(jump, JUMP_SPEED, b.vy[i]) + GRAVITY * DT
        u = jnp.minimum(b.u[i], HALF_COURT_LIMIT) + DT * vu
        y = b.y[i] + DT * vy
        # Floor and back wall: inelastic clamps of the box's extreme corners. The net never
        # touches the racket: PhysX's contacts see it at the teleported pose, 0.153 m away.
        at_back, at_floor = u <= RACKET_MIN_U, y <= RACKET_REST_Y
        vu = jnp.where(at_back, jnp.maximum(vu, 0.0), vu)
        vy = jnp.where(at_floor, jnp.maximum(vy, 0.0), vy)
        u, y = jnp.maximum(u, RACKET_MIN_U), jnp.maximum(y, RACKET_REST_Y)
        rackets.append((u, y, vu, vy, at_back, at_floor))

    # Ball vs rackets, both from the same pre-contact ball state: a normal impulse against the
    # racket's mass 4, where a racket pressed into the floor or a wall cannot give way along
    # that axis (the coupled contact PhysX's solver converges to); then the ball is projected
    # out of the box. The racket collides where discrete detection next sees it: at its pose
    # after the next teleport, min(u, -1), never past the court-half limit.
    new_rackets, touch, d_bvx, d_bvy, d_bx, d_by = [], [], 0.0, 0.0, 0.0, 0.0
    kicked = jnp.bool_(False)
    for i, (u, y, vu, vy, at_back, at_floor) in enumerate(rackets):
        n_u, n_y, depth = _ball_racket_contact(jnp.minimum(u, HALF_COURT_LIMIT), y, m[i] * bx, by)
        touching = depth > 0
        free_u = ~(at_back & (n_u > 0))
        free_y = ~(at_floor & (n_y > 0))
        impulse = racket_impulse(m[i] * bvx, bvy, vu, vy, n_u, n_y, touching, free_u, free_y)
        kicked = kicked | (impulse > 0)
        d_bvx = d_bvx + m[i] * impulse * n_u / BALL_MASS
        d_bvy = d_bvy + impulse * n_y / BALL_MASS
        push = jnp.where(touching, depth, 0.0)
        d_bx, d_by = d_bx + m[i] * push * n_u, d_by + push * n_y
        vu = vu - jnp.where(free_u, impulse * n_u / RACKET_MASS, 0.0)
        vy = vy - jnp.where(free_y, impulse * n_y / RACKET_MASS, 0.0)
        new_rackets.append((u, y, vu, vy))
        touch.append(touching)
    bvx, bvy, bx, by = bvx + d_bvx, bvy + d_bvy, bx + d_bx, by + d_by

    # HitWall callbacks, in Unity's order: trigger callbacks (the over-net exit, credited
    # through lastAgentHit as it stood, which then becomes A), then collision callbacks (a
    # racket's first touch, then a terminal collider).
    in_plane = bx**2 + (by - jnp.clip(by, TRIGGER_BOTTOM, TRIGGER_TOP)) ** 2 < BALL_RADIUS**2
    left_plane = b.in_plane & ~in_plane
    hit_reward = (
        jnp.where(left_plane & (b.last_hit == 0), HIT_REWARD, 0.0),
        jnp.where(left_plane & (b.last_hit != 0), HIT_REWARD, 0.0),
    )
    last_hit = jnp.where(left_plane, 0, b.last_hit)
    last_hit = jnp.where(touch[1] & ~b.touching[1], 1, jnp.where(touch[0] & ~b.touching[0], 0, last_hit))

    net_dx = bx - jnp.clip(bx, -NET_HALF_WIDTH, NET_HALF_WIDTH)
    net_dy = by - jnp.clip(by, NET_BOTTOM, NET_TOP)
    hit_net = net_dx**2 + net_dy**2 <= BALL_RADIUS**2
    hit_floor = by - BALL_RADIUS <= FLOOR_TOP
    hit_wall = jnp.abs(bx) + BALL_RADIUS >= WALL_INNER
    by_last_hit = jnp.where(last_hit == 0, 0, 1)
    faulty = jnp.where(hit_net, by_last_hit, jnp.where(hit_floor, jnp.where(bx < 0, 0, 1), by_last_hit))
    terminal = hit_net | hit_floor | hit_wall

    new = _Bodies(
        u=tuple(r[0] for r in new_rackets),
        y=tuple(r[1] for r in new_rackets),
        vu=tuple(r[2] for r in new_rackets),
        vy=tuple(r[3] for r in new_rackets),
        bx=bx, by=by, bvx=bvx, bvy=bvy,
        last_hit=last_hit.astype(jnp.int32), in_plane=in_plane, touching=tuple(touch), kicked=kicked,
    )
    return new, hit_reward, terminal, faulty


def observe(ps: TennisPhysics, ball_velocity_bug: bool = True) -> jax.Array:
    """The newest 8-float frame of each agent, (2, 8), each in its own mirrored frame."""
    racket_u = MIRROR * ps.racket_pos[:, 0]
    racket_vu = MIRROR * ps.racket_vel[:, 0]
    ball_u = MIRROR * ps.ball_pos[0]
    ball_y = jnp.broadcast_to(ps.ball_pos[1], (2,))
    if ball_velocity_bug:  # v0.4-v0.6 and the Udacity build read the racket's own rigidbody
        v6, v7 = racket_vu, ps.racket_vel[:, 1]
    else:
        v6, v7 = MIRROR * ps.ball_vel[0], jnp.broadcast_to(ps.ball_vel[1], (2,))
    return jnp.stack([racket_u, ps.racket_pos[:, 1], racket_vu, ps.racket_vel[:, 1], ball_u, ball_y, v6, v7], 1)


def positive_steps(max_steps) -> int:
    """``max_steps``, refused unless a positive int: every env's time limit is checked so."""
    if not isinstance(max_steps, int) or isinstance(max_steps, bool) or max_steps < 1:
        raise ValueError(f"max_steps must be a positive int, got {max_steps!r}")
    return max_steps


def check_action(action) -> None:
    """Raises ValueError naming the first NaN, Inf or out-of-range entry of a (2, 2) action."""
    a = np.asarray(action)
    for bad, what in ((np.isnan(a), "NaN"), (np.isinf(a), "Inf"), (np.abs(a) > 1.0, "outside [-1, 1]")):
        if bad.any():
            agent, dim = (int(i) for i in np.argwhere(bad)[0])
            raise ValueError(f"Tennis action for agent {'AB'[agent]} ({('move', 'jump')[dim]}) is {float(a[agent, dim])}: {what}")


class Tennis(Env):
    """Two rackets keep a ball in play; Brax ``Env`` API.

    ``state.obs``: float32 (2, 24), row 0 agent A (left), row 1 agent B, 3 stacked frames
    oldest first.  ``action``: (2, 2) per agent (move toward the net, jump), clipped to
    [-1, 1], NaN treated as 0.  ``state.reward``: (2,) this step's reward per agent.
    ``state.done``: float32 () 0/1.  ``state.info``: ``terminated`` (ball down or out),
    ``truncation`` (the time limit), ``returns`` (2,) episode sums so far, ``steps`` (int32).

    Stepping a done state continues from its final physics; use ``envs.AutoReset`` (or call
    ``reset``) to start the next episode.

    ``check_actions=True`` raises (through a host callback, so under jit, vmap and scan too)
    on an action that holds NaN or Inf or lies outside [-1, 1], naming the entry, instead of
    cleaning it silently; it costs a host round trip per step, so leave it off for training.
    """

    def __init__(self, ball_velocity_bug: bool = True, max_steps: int = MAX_STEPS, check_actions: bool = False):
        if not isinstance(ball_velocity_bug, bool):
            raise TypeError(f"ball_velocity_bug must be a bool, got {ball_velocity_bug!r}")
        self.ball_velocity_bug = ball_velocity_bug
        self.max_steps = positive_steps(max_steps)
        self.check_actions = bool(check_actions)

    def reset(self, rng: jax.Array) -> State:
        return self.init_state(serve(rng))

    def init_state(self, ps: TennisPhysics) -> State:
        """The first state of an episode that starts from ``ps`` (scripted scenarios, tests)."""
        obs = jnp.zeros((2, STACK * FRAME_SIZE), jnp.float32)
        obs = obs.at[:, -FRAME_SIZE:].set(observe(ps, self.ball_velocity_bug))
        zero = jnp.float32(0.0)
        info = {
            "terminated": zero,
            "truncation": zero,
            "returns": jnp.zeros((2,), jnp.float32),
            "steps": jnp.int32(0),
        }
        return State(pipeline_state=ps, obs=obs, reward=jnp.zeros((2,), jnp.float32), done=zero, info=info)

    def step(self, state: State, action: jax.Array) -> State:
        action = jnp.asarray(action, jnp.float32)
        if action.shape != (2, self.action_size):
            raise ValueError(f"action must have shape (2, {self.action_size}) per env, got {action.shape}")
        if self.check_actions:
            jax.debug.callback(check_action, action)
        action = jnp.clip(jnp.where(jnp.isnan(action), 0.0, action), -1.0, 1.0)

        def substep(carry, i):
            bodies, reward, alive = carry
            new, hit_reward, terminal, faulty = _substep(bodies, action)
            ends = alive & terminal
            reward = tuple(
                # SetReward(0) wipes the other agent's step reward; the faulty one loses 0.01.
                jnp.where(ends, jnp.where(faulty == a, r + h + FAULT_REWARD, 0.0), jnp.where(alive, r + h, r))
                for a, (r, h) in enumerate(zip(reward, hit_reward))
            )
            # MatchReset: lastAgentHit = -1 and the ball is teleported to the serve, but the
            # over-net trigger still holds it: its exit fires on the next physics step and pays
            # B. Within this env step when sub-steps remain; otherwise on the next episode's
            # first sub-step (the carried in_plane, see carry_over).
            exits = ends & new.in_plane & (i < SUBSTEPS - 1)
            reward = (reward[0], reward[1] + jnp.where(exits, HIT_REWARD, 0.0))
            new = new._replace(last_hit=jnp.where(ends, jnp.where(exits, 0, -1), new.last_hit).astype(jnp.int32),
                               in_plane=jnp.where(exits, False, new.in_plane))
            bodies = jax.tree.map(lambda n, o: jnp.where(alive, n, o), new, bodies)
            return (bodies, reward, alive & ~terminal), None

        zero = jnp.float32(0.0)
        carry = (_unpack(state.pipeline_state), (zero, zero), jnp.bool_(True))
        (bodies, reward, alive), _ = jax.lax.scan(substep, carry, jnp.arange(SUBSTEPS))
        terminated = ~alive
        reward = jnp.stack(reward).astype(jnp.float32)
        ps = _pack(bodies)

        steps = state.info["steps"] + 1
        truncation = (steps >= self.max_steps) & ~terminated
        frame = observe(ps, self.ball_velocity_bug)
        obs = jnp.concatenate([state.obs[:, FRAME_SIZE:], frame], axis=1)
        info = dict(state.info)
        info.update(
            terminated=terminated.astype(jnp.float32),
            truncation=truncation.astype(jnp.float32),
            returns=state.info["returns"] + reward,
            steps=steps,
        )
        done = (terminated | truncation).astype(jnp.float32)
        return state.replace(pipeline_state=ps, obs=obs, reward=reward, done=done, info=info)

    def carry_over(self, finished: State, new: State) -> State:
        """The next episode's first state after ``finished`` ended (``envs.AutoReset`` calls
        it): HitWall's lastAgentHit and the over-net trigger's hold on the ball outlive
        MatchReset in Unity. After an ordinary end they are the serve's own (-1, not held)."""
        ps = finished.pipeline_state
        # a time limit resets like any end (lastAgentHit = -1); a terminal step has set it already
        last_hit = jnp.where(finished.info["terminated"] > 0, ps.last_hit, -1).astype(jnp.int32)
        return new.replace(pipeline_state=new.pipeline_state.replace(last_hit=last_hit, in_plane=ps.in_plane))

    num_agents = 2
    """Rackets: A (left, row 0) and B (right, row 1)."""

    @property
    def observation_size(self) -> int:
        """Per agent: 3 stacked frames of 8 floats."""
        return STACK * FRAME_SIZE

    @property
    def action_size(self) -> int:
        """Per agent: (move, jump)."""
        return 2

    @property
    def backend(self) -> str:
        return "jax"
