"""Zero-sum Tennis: each HitWall rule, the tilt and the sweep, each on a constructed shot (docs/fidelity.md)."""
import jax
import jax.numpy as jnp
import numpy as np
import pytest

from envs import make_vec_env
from envs import tennis_competitive as C
from envs.registry import ENVS
from envs.registry import make as make_env

ENV = C.TennisCompetitive()
STEP = jax.jit(ENV.step)
STILL = np.zeros((2, 3), np.float32)


def point(ball_pos, ball_vel=(0.0, 0.0), racket_x=(-7.0, 7.0), racket_y=None, tilt=(0.0, 0.0), last_hit=-1, last_floor=C.SERVICE,
          net=False):
    """A point in the state a shot needs (rackets resting on the floor at their tilt unless placed)."""
    tilt = jnp.asarray(tilt, jnp.float32)
    rest = C.FLOOR_TOP + C.racket_half_extent(tilt)[1]
    y = rest if racket_y is None else jnp.asarray(racket_y, jnp.float32)
    ps = C.serve(jax.random.PRNGKey(0)).replace(
        racket_pos=jnp.stack([jnp.asarray(racket_x, jnp.float32), y], 1), tilt=tilt,
        ball_pos=jnp.asarray(ball_pos, jnp.float32), ball_vel=jnp.asarray(ball_vel, jnp.float32),
        last_hit=jnp.int32(last_hit), last_floor=jnp.int32(last_floor), net=jnp.bool_(net))
    return ENV.init_state(ps)


def play(state, action=STILL, steps=60):
    """Steps with one held action until the point ends; the states after each step."""
    out = []
    for _ in range(steps):
        state = STEP(state, jnp.asarray(action, jnp.float32))
        out.append(state)
        if state.done:
            break
    return out


def winner(states):
    """0 (A), 1 (B) or None, from the last state's rewards, which must be zero-sum."""
    last = states[-1]
    if not last.info["terminated"]:
        return None
    reward = np.asarray(last.reward)
    assert sorted(reward.tolist()) == [-1.0, 1.0] and all(not s.info["terminated"] for s in states[:-1])
    return int(np.argmax(reward))


def hold_tilt(a2, move=(0.0, 0.0)):
    return np.array([[move[0], 0.0, a2[0]], [move[1], 0.0, a2[1]]], np.float32)


def test_shapes_a_point_per_episode_and_the_observation_of_each_side():
    assert ENVS["tennis-competitive"].two_seat and ENVS["tennis-competitive"].builtin
    env = make_env("tennis-competitive")
    assert (env.observation_size, env.action_size, env.max_steps) == (27, 3, C.MAX_STEPS)
    s = env.reset(jax.random.PRNGKey(4))
    assert s.obs.shape == (2, 27) and not np.asarray(s.obs[:, :18]).any()
    s = play(s)[5]  # mid-flight: the ball falls at the clamped speed, each side sees it from its own
    o = np.asarray(s.obs[:, -9:])
    ps = s.pipeline_state
    np.testing.assert_allclose(o[:, 4], np.asarray(ps.ball_pos[0]) * np.array([1, -1]))
    np.testing.assert_allclose(o[:, 6:8], [[float(ps.ball_vel[0]), float(ps.ball_vel[1])], [-float(ps.ball_vel[0]), float(ps.ball_vel[1])]])
    assert (o[:, 8] == 0).all() and o[0, 7] < 0


def test_an_unreturned_serve_loses_the_point_for_the_side_it_drops_on():
    for side in (0, 1):
        x = (-7.0, 7.0)[side]
        states = play(point((x, 0.0), racket_x=(-3.0, 3.0)))
        assert winner(states) == 1 - side
        assert float(states[-1].pipeline_state.ball_pos[1]) - C.BALL_RADIUS == pytest.approx(C.FLOOR_TOP, abs=0.2)


def test_a_ball_bounces_once_on_the_receivers_floor_and_a_second_bounce_loses():
    # B's shot lands on A's floor: a legal bounce (the ball comes back up, net becomes set) ...
    s = point((-5.0, -6.0), (0.0, -6.0), racket_x=(-10.0, 7.0), last_hit=1, last_floor=C.UNSET)
    states = play(s, steps=3)
    ps = states[-1].pipeline_state
    assert winner(states) is None and int(ps.last_floor) == C.FLOOR_A and bool(ps.net) and float(ps.ball_vel[1]) > 0
    # ... and the second bounce on that floor gives B the point
    assert winner(play(states[-1])) == 1


def test_landing_on_your_own_floor_loses():
    assert winner(play(point((-5.0, -6.0), (0.0, -6.0), racket_x=(-10.0, 7.0), last_hit=0, last_floor=C.UNSET))) == 1


@pytest.mark.parametrize("last_floor, point_to", [(C.UNSET, 0), (C.FLOOR_A, 1)])
def test_the_back_wall_charges_a_long_shot_to_its_hitter_and_a_bounced_ball_to_the_receiver(last_floor, point_to):
    # B hits it past A's back wall: long, A's point; had it bounced on A's floor first, B's winner
    s = point((-11.0, -3.0), (-9.0, 0.0), racket_x=(-5.0, 7.0), last_hit=1, last_floor=last_floor, net=True)
    assert winner(play(s)) == point_to


def test_the_net_loses_the_point_for_its_hitter_until_the_ball_has_bounced_or_been_returned():
    s = point((-0.9, -6.45), (8.0, 0.0), racket_x=(-8.0, 8.0), last_hit=0, last_floor=C.UNSET, net=False)
    assert winner(play(s, steps=1)) == 1
    # after a return (net set), the net only bounces the ball back
    states = play(s.replace(pipeline_state=s.pipeline_state.replace(net=jnp.bool_(True))), steps=1)
    assert winner(states) is None and float(states[-1].pipeline_state.ball_vel[0]) == pytest.approx(-8.0)


def test_a_second_touch_by_the_same_racket_loses():
    # A hit last; the ball falls onto A's racket again
    s = point((-7.0, -5.0), (0.0, -5.0), racket_x=(-7.0, 7.0), last_hit=0, last_floor=C.UNSET, net=True)
    states = play(s, hold_tilt((0.0, 0.0)), steps=4)
    assert winner(states) == 1
    # the same ball after B's shot is A's legal return
    s = s.replace(pipeline_state=s.pipeline_state.replace(last_hit=jnp.int32(1)))
    states = play(s, hold_tilt((0.0, 0.0)), steps=4)
    assert winner(states) is None and int(states[-1].pipeline_state.last_hit) == 0


@pytest.mark.parametrize("a2, direction", [(-1.0, 1.0), (1.0, -1.0)])
def test_the_rackets_tilt_turns_the_face_and_with_it_the_return(a2, direction):
    # the same falling ball on a racket tilted up toward the net goes to the net, tilted away goes back
    s = point((-7.0, -5.0), (0.0, -5.0), racket_x=(-7.0, 7.0), tilt=(C.TILT * a2, 0.0), last_hit=1, last_floor=C.UNSET)
    states = play(s, hold_tilt((a2, 0.0)), steps=4)
    ps = next(t.pipeline_state for t in states if int(t.pipeline_state.last_hit) == 0)  # the step of the return
    assert direction * float(ps.ball_vel[0]) > 2.0 and float(ps.ball_vel[1]) > 0
    corners = np.asarray(C.racket_corners(ps))[0]
    (lu, ly), _ = C.racket_axes(jnp.float32(C.TILT * a2))
    length = corners[0] - corners[3]  # the box's long side, along (lu, ly)
    np.testing.assert_allclose(length / np.linalg.norm(length), [float(lu), float(ly)], atol=1e-5)


def test_a_racket_at_full_speed_hits_a_ball_it_would_pass_between_two_sub_steps():
    # the 0.13-thick face moves 0.6 m a sub-step toward a ball hanging in its path: the sweep finds the touch
    for x0 in np.linspace(-3.6, -3.0, 7):
        s = point((-2.0, -6.0), (0.0, 0.0), racket_x=(float(x0), 7.0), racket_y=(-6.0, C.FLOOR_TOP + C.HALF_LENGTH), last_hit=1,
                  last_floor=C.UNSET, net=True)
        ps = play(s, hold_tilt((0.0, 0.0), move=(1.0, 0.0)), steps=1)[-1].pipeline_state
        assert int(ps.last_hit) == 0 and float(ps.ball_vel[0]) >= C.T.BALL_SPEED_CLIP - 1e-4, x0


def test_the_jump_re_arms_in_mid_air_until_the_racket_is_above_its_test_height():
    s = point((-7.0, 6.0), racket_x=(-5.0, 5.0))
    heights = [float(t.pipeline_state.racket_pos[0, 1]) for t in play(s, np.array([[0, 1, 0], [0, 0, 0]], np.float32), steps=8)]
    single = C.FLOOR_TOP + C.HALF_LENGTH + C.T.JUMP_SPEED**2 / (2 * -C.T.GRAVITY)  # one jump from rest
    assert max(heights) > C.T.JUMP_MAX_Y > single


def test_a_point_that_never_ends_is_truncated_as_a_draw():
    env = C.TennisCompetitive(max_steps=3)
    s = env.init_state(point((-7.0, 6.0)).pipeline_state)
    for _ in range(3):
        s = env.step(s, STILL)
    assert float(s.info["truncation"]) == 1 and float(s.info["terminated"]) == 0 and not np.asarray(s.info["returns"]).any()


def test_the_scripted_opponent_keeps_a_rally_going_and_takes_a_seat_until_the_reset():
    vec = make_vec_env(64, ENV)
    s = vec.reset(jax.random.PRNGKey(0))

    def run(s, seats, steps):
        def f(s, _):
            s = jax.vmap(ENV.seat_builtin, in_axes=(0, None))(s, seats)
            n = vec.step(s, jnp.zeros((64, 2, 3)))
            return n, (n.done, n.pipeline_state.last_hit, n.info["final_returns"])
        return jax.lax.scan(f, s, None, length=steps)[1]

    # both seats scripted: most rallies go on over the net, shot after shot
    done, last_hit, _ = jax.jit(run, static_argnums=2)(s, jnp.array([True, True]), 300)
    changes = np.sum(np.diff(np.asarray(last_hit), axis=0) != 0, axis=0)
    assert np.median(changes) >= 10 and (np.asarray(done) > 0).any(0).mean() < 0.25
    # against a seat that stands still, the scripted seat wins its points
    done, _, returns = jax.jit(run, static_argnums=2)(s, jnp.array([False, True]), 300)
    won = np.asarray(returns)[np.asarray(done) > 0]
    assert len(won) > 64 and (won[:, 1] > 0).mean() > 0.9


def test_a_rally_renders_on_its_own_court():
    from envs.render import render_frames

    s = ENV.seat_builtin(ENV.reset(jax.random.PRNGKey(1)), jnp.array([True, True]))
    _, traj = jax.lax.scan(lambda s, _: (n := ENV.step(s, jnp.zeros((2, 3))), n.pipeline_state), s, None, length=30)
    frames = render_frames(traj, width=240)
    assert frames.shape[:2] == (30, 135) and frames.dtype == np.uint8
    yellow = (frames[..., 0] > 200) & (frames[..., 1] > 170) & (frames[..., 2] < 80)
    assert yellow.any(axis=(1, 2)).all() and not np.array_equal(frames[0], frames[-1])
    with pytest.raises(TypeError, match="draws Tennis physics"):
        render_frames(traj.ball_pos)
