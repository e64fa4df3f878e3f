"""Zero-sum Tennis: the ML-Agents 0.14-1.x build (one point per episode, +1 / -1), in JAX.

From ML-Agents 0.14 until Tennis left the examples, Tennis was a game: each point pays +1 to
its winner and -1 to its loser, the racket tilts on a third action, and ``HitWall.cs`` plays
by the rules of tennis (back walls, a double bounce, the net, a double touch). Sources,
decisions and validation: ``docs/fidelity.md`` ("Zero-sum Tennis").

Shared with ``envs.tennis`` (the same in both builds): the time step, sub-steps, gravity,
masses, ball speed clamp, bounce threshold, racket speed, jump, court-half teleport, the
serve, and the ball-racket contact and impulse. Its own here: the court (floor, net, walls),
the 0.25 ball, the thin tilting racket, the ball's bounces on the floor and net, the rules,
the 9-float observation, and a scripted opponent that can take a seat (``seat_builtin``).
"""
from __future__ import annotations

import math

import jax
import jax.numpy as jnp
from flax import struct

from envs import tennis as T
from envs.tennis import Env, State

# --- geometry (TennisArea.prefab, area coordinates) -------------------------------------------
FLOOR_TOP = -6.9
NET_HALF_WIDTH = 0.061
NET_BOTTOM, NET_TOP = -7.5, -6.4332
WALL_INNER = 11.88
BALL_RADIUS = 0.25
# The racket box: 0.98831 along its length, 0.12669 thick, centred on the transform.
HALF_LENGTH, HALF_THICK = 0.494153, 0.063345
TILT = math.radians(55.0)
"""The racket's tilt per unit of action 2: its face normal points TILT * a2 below +x (own frame)."""

# --- rules (HitWall.cs) ------------------------------------------------------------------
SERVICE, UNSET, FLOOR_A, FLOOR_B = 0, 1, 2, 3
"""``lastFloorHit``: the serve's drop, a racket's touch since the last bounce, a bounce on A's or B's floor."""
WIN = 1.0
MAX_STEPS = 1000
"""The truncation of a point that never ends (Unity has none: ``MaxStep: 0``)."""
FRAME_SIZE = 9


@struct.dataclass
class CompetitivePhysics:
    """The game's state beyond the observation stack (world coordinates).

    racket_pos, racket_vel: (2, 2) [A/B, (x, y)]; tilt: (2,) each racket's tilt in its own
    frame (radians, ``TILT * a2`` of its last action); ball_pos, ball_vel: (2,); last_hit: int32
    () -1 (nobody since the serve), 0 (A), 1 (B); last_floor: int32 () SERVICE, UNSET, FLOOR_A
    or FLOOR_B; net: bool () HitWall's ``net`` (set once the ball has bounced or been returned
    since the serve: the net then no longer ends the point); touching: bool (2,), the ball in
    contact with each racket; kicked: bool (), a racket impulse in the last sub-step (the ball
    then moves once unclamped, as in ``envs.tennis``); scripted: bool (2,), the seats the
    scripted opponent plays (``seat_builtin``).
    """

    racket_pos: jax.Array
    racket_vel: jax.Array
    tilt: jax.Array
    ball_pos: jax.Array
    ball_vel: jax.Array
    last_hit: jax.Array
    last_floor: jax.Array
    net: jax.Array
    touching: jax.Array
    kicked: jax.Array
    scripted: jax.Array


def serve(rng: jax.Array, scripted: jax.Array | None = None) -> CompetitivePhysics:
    """MatchReset + both agents' OnEpisodeBegin: ``envs.tennis.serve``'s drop and rackets, a
    fresh point (SERVICE, no touch, ``net`` False), rackets untilted."""
    ps = T.serve(rng)
    return CompetitivePhysics(
        racket_pos=ps.racket_pos, racket_vel=ps.racket_vel, tilt=jnp.zeros((2,), jnp.float32),
        ball_pos=ps.ball_pos, ball_vel=ps.ball_vel, last_hit=jnp.int32(-1), last_floor=jnp.int32(SERVICE),
        net=jnp.bool_(False), touching=jnp.zeros((2,), bool), kicked=jnp.bool_(False),
        scripted=jnp.zeros((2,), bool) if scripted is None else scripted,
    )


def racket_axes(tilt):
    """The racket's unit axes in its own frame: (length, face normal), each a (u, y) pair."""
    s, c = jnp.sin(tilt), jnp.cos(tilt)
    return (s, c), (c, -s)


def racket_half_extent(tilt):
    """Half the racket's axis-aligned extent, (along u, along y)."""
    s, c = jnp.abs(jnp.sin(tilt)), jnp.abs(jnp.cos(tilt))
    return HALF_LENGTH * s + HALF_THICK * c, HALF_LENGTH * c + HALF_THICK * s


def racket_corners(ps: CompetitivePhysics) -> jax.Array:
    """World corners of both racket boxes, (2, 4, 2); for rendering and tests."""
    signs = jnp.array([[1, 1], [1, -1], [-1, -1], [-1, 1]], jnp.float32)
    (lu, ly), (fu, fy) = racket_axes(ps.tilt[:, None])
    u = signs[:, 0] * HALF_LENGTH * lu + signs[:, 1] * HALF_THICK * fu
    y = signs[:, 0] * HALF_LENGTH * ly + signs[:, 1] * HALF_THICK * fy
    x = ps.racket_pos[:, :1] + T.MIRROR[:, None] * u
    return jnp.stack([x, ps.racket_pos[:, 1:2] + y], axis=-1)


SWEEP = (0.25, 0.5, 0.75, 1.0)
"""Where along a sub-step's relative motion the ball-racket contact is tested: PhysX's
continuous detection (both bodies are CCD) never lets the 0.5 ball pass through the 0.13 racket,
which moves up to 0.6 m in a sub-step."""


def _racket_contact(rel0_u, rel0_y, rel1_u, rel1_y, tilt):
    """The first touch along the ball's motion relative to one racket (from rel0 to rel1, its
    centre's offset from the racket's, own frame): (n_u, n_y, depth, rel_u, rel_y) there, or at
    rel1 with depth <= 0 when it never touches."""
    axis_l, axis_f = racket_axes(tilt)
    t = jnp.asarray(SWEEP, jnp.float32)
    ru, ry = rel0_u + t * (rel1_u - rel0_u), rel0_y + t * (rel1_y - rel0_y)
    n_u, n_y, depth = T.box_contact(ru, ry, axis_l, axis_f, HALF_LENGTH, HALF_THICK, BALL_RADIUS)
    first = jnp.argmax(depth > 0)  # the last sample when none touches
    return n_u[first], n_y[first], depth[first], ru[first], ry[first]


def _rules(winner, last_hit, last_floor, net, racket_touch, net_touch, floor_touch, floor_side, wall_touch, wall_side):
    """HitWall's OnCollisionEnter for this sub-step's contacts, racket A's then B's, the net's,
    the floor's, the walls'; the first that ends the point decides it (winner 0 A, 1 B, -1
    none yet)."""
    for x in range(2):  # a racket's first touch: a double touch loses, else it is the last to hit
        fires = (winner < 0) & racket_touch[x]
        winner = jnp.where(fires & (last_hit == x), 1 - x, winner)
        ok = fires & (last_hit != x)
        net = jnp.where(ok & (last_floor != SERVICE), True, net)
        last_hit = jnp.where(ok, x, last_hit)
        last_floor = jnp.where(ok, UNSET, last_floor)
    # the net, until the ball has bounced or been returned: the side that hit it loses
    fires = (winner < 0) & net_touch & ~net
    winner = jnp.where(fires & (last_hit >= 0), 1 - last_hit, winner)
    # a floor: the side's own hit landing on it, a second bounce or the unreturned serve lose
    fires = (winner < 0) & floor_touch
    own = floor_side + FLOOR_A
    loses = (last_hit == floor_side) | (last_floor == own) | (last_floor == SERVICE)
    winner = jnp.where(fires & loses, 1 - floor_side, winner)
    last_floor = jnp.where(fires & ~loses, own, last_floor)
    net = jnp.where(fires & ~loses, True, net)
    # a back wall: the side's own hit or a ball that bounced on its floor loses; else it was hit long
    fires = (winner < 0) & wall_touch
    loses = (last_hit == wall_side) | (last_floor == wall_side + FLOOR_A)
    winner = jnp.where(fires, jnp.where(loses, 1 - wall_side, wall_side), winner)
    return winner, last_hit, last_floor, net


def _bounce(v_u, v_y, n_u, n_y):
    """A ball velocity after a frictionless contact of restitution 1 with a static collider
    (0 along the normal below BOUNCE_THRESHOLD), approaching along -n."""
    v_n = v_u * n_u + v_y * n_y
    e = jnp.where(-v_n >= T.BOUNCE_THRESHOLD, 1.0, 0.0)
    dv = jnp.where(v_n < 0, -(1.0 + e) * v_n, 0.0)
    return v_u + dv * n_u, v_y + dv * n_y


def _substep(ps: CompetitivePhysics, action: jax.Array):
    """One 0.02 s physics step of a live point. Returns (physics, winner: -1, 0 A or 1 B)."""
    m = (1.0, -1.0)
    clamp = lambda v: jnp.where(ps.kicked, v, jnp.clip(v, -T.BALL_SPEED_CLIP, T.BALL_SPEED_CLIP))
    bx0, by0 = ps.ball_pos[0], ps.ball_pos[1]
    bvx = clamp(ps.ball_vel[0])
    bvy = clamp(ps.ball_vel[1]) + T.GRAVITY * T.DT
    bx, by = bx0 + T.DT * bvx, by0 + T.DT * bvy

    rackets = []
    for i in range(2):
        # OnActionReceived (every physics step): tilt, move, jump on the height test (it re-arms in
        # mid-air below y = -1.5), the court-half teleport; then gravity and the floor and back wall.
        tilt = TILT * action[i, 2]
        half_u, half_y = racket_half_extent(tilt)
        u_prev = jnp.minimum(m[i] * ps.racket_pos[i, 0], T.HALF_COURT_LIMIT)
        vu = T.RACKET_SPEED * action[i, 0]
        jump = (action[i, 1] > 0.5) & (ps.racket_pos[i, 1] < T.JUMP_MAX_Y)
        vy = jnp.where(jump, T.JUMP_SPEED, ps.racket_vel[i, 1]) + T.GRAVITY * T.DT
        u = u_prev + T.DT * vu
        y = ps.racket_pos[i, 1] + T.DT * vy
        at_back, at_floor = u <= -WALL_INNER + half_u, y <= FLOOR_TOP + half_y
        vu, vy = jnp.where(at_back, jnp.maximum(vu, 0.0), vu), jnp.where(at_floor, jnp.maximum(vy, 0.0), vy)
        u, y = jnp.maximum(u, -WALL_INNER + half_u), jnp.maximum(y, FLOOR_TOP + half_y)
        rackets.append((u, y, vu, vy, tilt, at_back, at_floor, u_prev, ps.racket_pos[i, 1]))

    # Ball vs rackets, both from the same pre-contact ball, swept along the sub-step (SWEEP) with
    # the racket where the next teleport puts it (as in envs.tennis); the ball is put back where
    # it first touched and projected out of the box.
    touch, d_bvx, d_bvy, d_bx, d_by, kicked, new_rackets = [], 0.0, 0.0, 0.0, 0.0, jnp.bool_(False), []
    for i, (u, y, vu, vy, tilt, at_back, at_floor, u_prev, y_prev) in enumerate(rackets):
        pose = jnp.minimum(u, T.HALF_COURT_LIMIT)
        n_u, n_y, depth, ru, ry = _racket_contact(m[i] * bx0 - u_prev, by0 - y_prev, m[i] * bx - pose, by - y, tilt)
        touching = depth > 0
        free_u, free_y = ~(at_back & (n_u > 0)), ~(at_floor & (n_y > 0))
        impulse = T.racket_impulse(m[i] * bvx, bvy, vu, vy, n_u, n_y, touching, free_u, free_y)
        kicked = kicked | (impulse > 0)
        d_bvx, d_bvy = d_bvx + m[i] * impulse * n_u / T.BALL_MASS, d_bvy + impulse * n_y / T.BALL_MASS
        at_u, at_y = pose + ru + depth * n_u, y + ry + depth * n_y
        d_bx = d_bx + jnp.where(touching, m[i] * at_u - bx, 0.0)
        d_by = d_by + jnp.where(touching, at_y - by, 0.0)
        vu = vu - jnp.where(free_u, impulse * n_u / T.RACKET_MASS, 0.0)
        vy = vy - jnp.where(free_y, impulse * n_y / T.RACKET_MASS, 0.0)
        new_rackets.append((m[i] * u, y, m[i] * vu, vy, tilt))
        touch.append(touching)
    bvx, bvy, bx, by = bvx + d_bvx, bvy + d_bvy, bx + d_bx, by + d_by

    # The static colliders: the net and the floor bounce the ball (restitution 1); a wall ends the point.
    n_u, n_y, depth = T.box_contact(bx, by - 0.5 * (NET_BOTTOM + NET_TOP), (1.0, 0.0), (0.0, 1.0), NET_HALF_WIDTH,
                                    0.5 * (NET_TOP - NET_BOTTOM), BALL_RADIUS)
    net_touch = (depth > 0) & (bvx * n_u + bvy * n_y < 0)
    nvx, nvy = _bounce(bvx, bvy, n_u, n_y)
    bvx, bvy = jnp.where(net_touch, nvx, bvx), jnp.where(net_touch, nvy, bvy)
    bx, by = bx + jnp.where(depth > 0, depth * n_u, 0.0), by + jnp.where(depth > 0, depth * n_y, 0.0)
    floor_touch = (by - BALL_RADIUS <= FLOOR_TOP) & (bvy < 0)
    bvy = jnp.where(floor_touch, _bounce(0.0, bvy, 0.0, 1.0)[1], bvy)
    by = jnp.maximum(by, FLOOR_TOP + BALL_RADIUS)
    wall_touch = jnp.abs(bx) + BALL_RADIUS >= WALL_INNER
    side = jnp.where(bx < 0, 0, 1)

    fresh = [t & ~p for t, p in zip(touch, ps.touching)]
    winner, last_hit, last_floor, net = _rules(jnp.int32(-1), ps.last_hit, ps.last_floor, ps.net, fresh, net_touch, floor_touch,
                                               side, wall_touch, side)
    new = ps.replace(
        racket_pos=jnp.stack([jnp.stack([r[0], r[1]]) for r in new_rackets]),
        racket_vel=jnp.stack([jnp.stack([r[2], r[3]]) for r in new_rackets]),
        tilt=jnp.stack([r[4] for r in new_rackets]),
        ball_pos=jnp.stack([bx, by]), ball_vel=jnp.stack([bvx, bvy]),
        last_hit=last_hit.astype(jnp.int32), last_floor=last_floor.astype(jnp.int32), net=net,
        touching=jnp.stack(touch), kicked=kicked,
    )
    return new, winner


def observe(ps: CompetitivePhysics) -> jax.Array:
    """The newest 9-float frame of each seat, (2, 9), in its own mirrored frame: racket x, y, vx,
    vy, ball x, y, vx, vy, and the z component of the racket's rotation quaternion, which
    ``Euler(0, -180, 90 + 55 a2)`` keeps at 0 (Unity reads it as a float under 1e-7)."""
    m = T.MIRROR
    by, bvy = jnp.broadcast_to(ps.ball_pos[1], (2,)), jnp.broadcast_to(ps.ball_vel[1], (2,))
    return jnp.stack([m * ps.racket_pos[:, 0], ps.racket_pos[:, 1], m * ps.racket_vel[:, 0], ps.racket_vel[:, 1],
                      m * ps.ball_pos[0], by, m * ps.ball_vel[0], bvy, jnp.zeros((2,), jnp.float32)], 1)


SCRIPT_HIT_Y = -5.0
"""The height at which the scripted opponent meets the ball."""


def scripted_action(ps: CompetitivePhysics) -> jax.Array:
    """The scripted opponent's actions for both seats, (2, 3): while the ball is on its side it
    runs to just behind where the ball's free flight comes down to SCRIPT_HIT_Y (home, 6 m
    back, otherwise), jumps at a falling ball within reach, and holds its face tilted up
    toward the net."""
    obs = observe(ps)
    u, y, bu, by, bvu, bvy = obs[:, 0], obs[:, 1], obs[:, 4], obs[:, 5], obs[:, 6], obs[:, 7]
    g = -T.GRAVITY
    fall = (bvy + jnp.sqrt(jnp.maximum(bvy**2 + 2.0 * g * (by - SCRIPT_HIT_Y), 0.0))) / g
    landing = bu + jnp.clip(bvu, -T.BALL_SPEED_CLIP, T.BALL_SPEED_CLIP) * fall
    mine = landing < 0
    target = jnp.where(mine, jnp.clip(landing - 0.3, -WALL_INNER + 0.6, T.HALF_COURT_LIMIT), -6.0)
    move = jnp.clip((target - u) / (T.SUBSTEPS * T.DT * T.RACKET_SPEED), -1.0, 1.0)  # there in one env step
    reach = (bu < 0) & (jnp.abs(bu - u) < 1.2) & (by > y) & (by - y < 2.5) & (bvy < 0)
    return jnp.stack([move, jnp.where(reach, 1.0, 0.0), jnp.full((2,), -1.0)], 1)


class TennisCompetitive(Env):
    """Zero-sum Tennis, a point per episode; Brax ``Env`` API.

    ``state.obs``: float32 (2, 27), row 0 racket A (left), row 1 racket B, 3 stacked 9-float
    frames oldest first. ``action``: (2, 3) per racket (move toward the net, jump, tilt),
    clipped to [-1, 1], NaN read as 0. ``state.reward``: (2,) +1 to the point's winner and -1
    to its loser on its last step, 0 otherwise. ``info``: ``terminated`` (the point ended),
    ``truncation`` (``max_steps``, a drawn point), ``returns`` (2,), ``steps``.
    """

    num_agents = 2
    """Rackets: A (left, row 0) and B (right, row 1)."""

    def __init__(self, max_steps: int = MAX_STEPS):
        self.max_steps = T.positive_steps(max_steps)

    def reset(self, rng: jax.Array) -> State:
        return self.init_state(serve(rng))

    def init_state(self, ps: CompetitivePhysics) -> State:
        """The first state of a point that starts from ``ps`` (constructed shots, tests)."""
        obs = jnp.zeros((2, T.STACK * FRAME_SIZE), jnp.float32).at[:, -FRAME_SIZE:].set(observe(ps))
        zero = jnp.float32(0.0)
        info = {"terminated": zero, "truncation": zero, "returns": jnp.zeros((2,), jnp.float32), "steps": jnp.int32(0)}
        return State(pipeline_state=ps, obs=obs, reward=jnp.zeros((2,), jnp.float32), done=zero, info=info)

    def seat_builtin(self, state: State, seats: jax.Array) -> State:
        """The point of ``state`` with the scripted opponent (``scripted_action``) playing each
        seat where ``seats`` ((2,) bool: A, B) is True, from the next step on (the actions given
        for that seat are then ignored); the flags hold until the env resets."""
        return state.replace(pipeline_state=state.pipeline_state.replace(scripted=jnp.asarray(seats, bool)))

    def step(self, state: State, action: jax.Array) -> State:
        action = jnp.asarray(action, jnp.float32)
        if action.shape != (2, self.action_size):
            raise ValueError(f"action must have shape (2, {self.action_size}) per env, got {action.shape}")
        action = jnp.clip(jnp.where(jnp.isnan(action), 0.0, action), -1.0, 1.0)
        ps = state.pipeline_state
        action = jnp.where(ps.scripted[:, None], scripted_action(ps), action)

        def substep(carry, _):
            ps, winner = carry
            new, won = _substep(ps, action)
            live = winner < 0
            ps = jax.tree.map(lambda n, o: jnp.where(live, n, o), new, ps)
            return (ps, jnp.where(live, won, winner)), None

        (ps, winner), _ = jax.lax.scan(substep, (ps, jnp.int32(-1)), None, length=T.SUBSTEPS)
        terminated = winner >= 0
        reward = jnp.where(terminated, jnp.where(jnp.arange(2) == winner, WIN, -WIN), 0.0).astype(jnp.float32)
        steps = state.info["steps"] + 1
        truncation = (steps >= self.max_steps) & ~terminated
        obs = jnp.concatenate([state.obs[:, FRAME_SIZE:], observe(ps)], axis=1)
        info = dict(state.info)
        info.update(terminated=terminated.astype(jnp.float32), truncation=truncation.astype(jnp.float32),
                    returns=state.info["returns"] + reward, steps=steps)
        return state.replace(pipeline_state=ps, obs=obs, reward=reward, done=(terminated | truncation).astype(jnp.float32), info=info)

    @property
    def observation_size(self) -> int:
        """Per racket: 3 stacked frames of 9 floats."""
        return T.STACK * FRAME_SIZE

    @property
    def action_size(self) -> int:
        """Per racket: (move, jump, tilt)."""
        return 3

    @property
    def backend(self) -> str:
        return "jax"
