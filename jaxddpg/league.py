"""``python -m jaxddpg.league RUN... --out DIR``: saved policies play each other round-robin
on a two-seat game, and one Elo rating per player is fitted to every game.

Each RUN is a folder written by ``python -m jaxddpg.train`` on an env whose seats see and act
with the league game's sizes (for ``evojax/slimevolley-2p``: a run of ``evojax/slimevolley``
or of the two-seat game itself); the greedy policy of its agent 0 plays either seat, each
seat seeing the game from its own side. ``--builtin`` adds the game's built-in policy, which
then anchors the ratings at 1200 (ML-Agents' initial Elo); otherwise their mean sits there.
Every pair plays ``--games`` games, half with each player in seat 0 (agent 0: SlimeVolley's
right, competitive Tennis's racket A), each from its own
serve; the side with more points when a game ends wins it, and a game level on points at the
time limit is a draw. Writes league.csv (the table), league.json (every pair's record and the
settings) and league.png (the ratings with their 95% intervals).
"""
from __future__ import annotations

import csv
import io
import json
import sys
from dataclasses import dataclass
from pathlib import Path
from typing import Callable, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
import tyro

from envs.registry import ENVS, check_name, make
from jaxddpg import greedy, stats
from jaxddpg.artifacts import atomic_write, config_dict
from jaxddpg.config import check_count
from jaxddpg.devices import use_cpu_lowerings
from jaxddpg.evaluate import load_policy
from jaxddpg.loop import build

OUTPUTS = ("league.csv", "league.json", "league.png")
BUILTIN = "builtin"


@dataclass(frozen=True)
class Args:
    """Play saved policies against each other round-robin and fit their Elo ratings."""

    runs: tyro.conf.Positional[tuple[Path, ...]] = ()
    """Folders written by python -m jaxddpg.train."""
    out: Path = Path("league")
    """Where to write league.csv, league.json and league.png."""
    env: str = "evojax/slimevolley-2p"
    """The two-seat game they play."""
    games: int = 100
    """Games per pair, half with each player in seat 0 (an even number)."""
    builtin: bool = True
    """Add the game's built-in policy as a player."""
    seed: int = 0
    """Seed of the serves."""
    resamples: int = 1000
    """Bootstrap resamples for the ratings' intervals."""
    force: bool = False
    """Overwrite a league already in --out."""


class Player(NamedTuple):
    """A league player: ``act(variables, obs (games, obs_size)) -> actions (games,
    action_size)`` for one seat, or the game's built-in policy (``builtin``). Players of one
    ``kind`` share ``act``, so their games share one compiled program."""

    name: str
    act: Callable
    variables: object
    builtin: bool
    kind: str


def builtin_player() -> Player:
    return Player(BUILTIN, lambda _, obs: jnp.zeros(obs.shape[:1] + (3,), jnp.float32), (), True, BUILTIN)


def run_player(run: Path, env, name: str) -> Player:
    """Agent 0 of a saved run, refused unless its env's seats have the league game's sizes."""
    config, variables = load_policy(run)
    _, _, spec, agent = build(config)
    if (spec.obs_size, spec.action_size) != (env.observation_size, env.action_size):
        raise ValueError(f"{run}: trained on {config.env} (a seat observes {spec.obs_size} and acts with {spec.action_size}); "
                         f"the league's game seats observe {env.observation_size} and act with {env.action_size}")
    kind = json.dumps({k: v for k, v in config_dict(config).items() if k != "total_steps"}, sort_keys=True)
    return agent_player(name, agent, variables, spec.num_agents, kind)


def agent_player(name: str, agent, variables, num_agents: int, kind: str) -> Player:
    """Agent 0 of a trained ``agent`` (its actor ``variables``, ``num_agents`` agents) as a
    player of either seat: every agent reads the seat's observation, agent 0's move is played."""
    act = lambda v, obs: agent.policy(v, jnp.repeat(obs[:, None], num_agents, 1))[:, 0]
    return Player(name, act, variables, False, kind)


def play(env, task, players: list[Player], games: int, key: jax.Array):
    """Every pair's games: (seat 0's player, seat 1's, seat 0's points) each, one array per
    field, games per pair in pair order, the first half of each pair's with the lower index in
    seat 0."""
    programs = {}

    def program(first: Player, second: Player):
        def scores(v_first, v_second, keys):
            policy = lambda obs: jnp.stack([first.act(v_first, obs[:, 0]), second.act(v_second, obs[:, 1])], 1)
            seats = jnp.array([first.builtin, second.builtin])
            seat = (lambda states: jax.vmap(env.seat_builtin, in_axes=(0, None))(states, seats)) if first.builtin or second.builtin else None
            return greedy.play(env, task, policy, keys, seat)[0]

        return programs.setdefault((first.kind, second.kind), jax.jit(scores))

    firsts, seconds, points = [], [], []
    for p, (a, b) in enumerate((a, b) for a in range(len(players)) for b in range(a + 1, len(players))):
        for half, (f, s) in enumerate(((a, b), (b, a))):
            keys = jax.random.split(jax.random.fold_in(key, 2 * p + half), games // 2)
            points.append(np.asarray(program(players[f], players[s])(players[f].variables, players[s].variables, keys)))
            firsts.append(np.full(games // 2, f))
            seconds.append(np.full(games // 2, s))
    return np.concatenate(firsts), np.concatenate(seconds), np.concatenate(points)


def table(names: list[str], first, second, points, anchor: int | None, resamples: int, seed: int) -> list[dict]:
    """One row per player, best first: its Elo with the 95% interval, and its record."""
    outcome = np.sign(points) * 0.5 + 0.5  # for seat 0: 1 won, 0.5 level, 0 lost
    rating, lo, hi = stats.elo_interval(len(names), first, second, outcome, anchor, resamples, seed)
    rows = []
    for i, name in enumerate(names):
        mine = np.concatenate([points[first == i], -points[second == i]])
        rows.append({"player": name, "elo": float(rating[i]), "elo_low": float(lo[i]), "elo_high": float(hi[i]),
                     "games": len(mine), "won": int((mine > 0).sum()), "level": int((mine == 0).sum()),
                     "lost": int((mine < 0).sum()), "mean_margin": float(mine.mean())})
    return sorted(rows, key=lambda r: -r["elo"])


def plot(path: Path, rows: list[dict]) -> None:
    from jaxddpg.report import _pyplot

    plt = _pyplot()
    rows = rows[::-1]
    fig, ax = plt.subplots(figsize=(6, 0.45 * len(rows) + 1.2))
    y = np.arange(len(rows))
    elo = np.array([r["elo"] for r in rows])
    err = np.array([[r["elo"] - r["elo_low"] for r in rows], [r["elo_high"] - r["elo"] for r in rows]])
    ax.errorbar(elo, y, xerr=err, fmt="o", capsize=3)
    ax.set_yticks(y, [r["player"] for r in rows])
    ax.set_xlabel("Elo (95% bootstrap interval)")
    ax.grid(axis="x", alpha=0.3)
    fig.tight_layout()
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=120)
    plt.close(fig)
    atomic_write(path, buf.getvalue())


def _names(runs: tuple[Path, ...]) -> list[str]:
    """Each run's folder name, or its whole path where two share a name."""
    short = [Path(r).name or str(r) for r in runs]
    return [n if short.count(n) == 1 else str(r) for n, r in zip(short, runs)]


def _check(args: Args):
    check_name(args.env)
    entry = ENVS[args.env]
    if not entry.two_seat:
        raise ValueError(f"--env {args.env}: the league plays a game of two seats, one agent each "
                         f"(one of {[n for n, e in ENVS.items() if e.two_seat]})")
    check_count("--games", args.games, 2)
    if args.games % 2:
        raise ValueError(f"--games={args.games}: must be even (half with each player in seat 0)")
    check_count("--resamples", args.resamples, 1)
    check_count("--seed", args.seed, 0)
    if len(set(map(Path, args.runs))) != len(args.runs):
        raise ValueError("a run is named twice")
    if len(args.runs) + args.builtin < 2:
        raise ValueError("a league needs at least two players: give two runs, or one with --builtin")
    held = [name for name in OUTPUTS if (args.out / name).exists()]
    if held and not args.force:
        raise FileExistsError(f"{args.out} already holds {', '.join(held)}; pass --force to overwrite, or choose another --out")
    if args.builtin and not entry.builtin:
        raise ValueError(f"--env {args.env} has no built-in policy: pass --no-builtin")
    return make(args.env), entry.task


def main(argv: list[str] | None = None) -> list[dict]:
    """The command line, for a fresh process: it applies the CPU lowerings for the rest of it."""
    args = tyro.cli(Args, args=argv)
    use_cpu_lowerings()
    try:
        env, task = _check(args)
        players = [run_player(run, env, name) for run, name in zip(args.runs, _names(args.runs))]
    except (FileNotFoundError, FileExistsError, ValueError) as e:
        print(f"error: {e}", file=sys.stderr)
        raise SystemExit(2)
    players += [builtin_player()] if args.builtin else []
    first, second, points = play(env, task, players, args.games, jax.random.PRNGKey(args.seed))
    names = [p.name for p in players]
    rows = table(names, first, second, points, names.index(BUILTIN) if args.builtin else None, args.resamples, args.seed)
    args.out.mkdir(parents=True, exist_ok=True)
    buf = io.StringIO()
    w = csv.DictWriter(buf, fieldnames=list(rows[0]))
    w.writeheader()
    w.writerows({k: f"{v:.1f}" if isinstance(v, float) else v for k, v in r.items()} for r in rows)
    atomic_write(args.out / "league.csv", buf.getvalue())
    pairs = [{"seat0": names[f], "seat1": names[s], "games": int(n), "seat0_mean_points": float(points[(first == f) & (second == s)].mean())}
             for (f, s), n in zip(*np.unique(np.stack([first, second], 1), axis=0, return_counts=True))]
    about = {"env": args.env, "games_per_pair": args.games, "seed": args.seed, "resamples": args.resamples,
             "runs": [str(r) for r in args.runs], "anchor": BUILTIN if args.builtin else "mean", "table": rows, "pairs": pairs}
    atomic_write(args.out / "league.json", json.dumps(about, indent=2) + "\n")
    plot(args.out / "league.png", rows)
    width = max(len(n) for n in names)
    print(f"{'player':<{width}}  {'Elo':>6}  {'95% interval':>15}  won-level-lost")
    for r in rows:
        print(f"{r['player']:<{width}}  {r['elo']:6.0f}  [{r['elo_low']:6.0f}, {r['elo_high']:6.0f}]  {r['won']}-{r['level']}-{r['lost']}")
    return rows


if __name__ == "__main__":
    main()
