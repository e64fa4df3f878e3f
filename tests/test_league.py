"""The league (``jaxddpg.league``): saved policies and the built-in one play round-robin on
Slime Volleyball, and the Elo fit behind its table."""
import json

import jax
import numpy as np
import pytest

from jaxddpg import league, stats
from jaxddpg.artifacts import atomic_write, config_dict, save_networks
from jaxddpg.loop import build
from shared import TINY, refused


def _saved(path, c, seed=0):
    """A run folder as ``python -m jaxddpg.train`` leaves it, holding ``c``'s untrained actor."""
    agent = build(c).agent
    path.mkdir(parents=True)
    digests = save_networks(path, {"actor": agent.export(agent.init(jax.random.PRNGKey(seed)))["actor"]})
    atomic_write(path / "results.json", json.dumps({"config": config_dict(c), "seed": seed, "sha256": digests}))
    return path


def test_elo_fits_every_game_at_once_and_anchors_one_player():
    """3 wins in 4 are 400 log10(3) Elo points apart; the virtual draw per pair pulls that to
    400 log10(300.5 / 100.5) and keeps a player who won every game finite."""
    rating = stats.elo(2, [0] * 400, [1] * 400, [1.0] * 300 + [0.0] * 100, anchor=1)
    assert rating[1] == 1200.0 and rating[0] - 1200.0 == pytest.approx(400 * np.log10(300.5 / 100.5), abs=0.01)
    swept = stats.elo(3, [0, 0, 1, 1], [1, 2, 2, 0], [1.0, 1.0, 1.0, 0.0])
    assert np.isfinite(swept).all() and swept.mean() == pytest.approx(1200.0) and swept[0] > swept[1] > swept[2]
    rating, low, high = stats.elo_interval(2, [0] * 40, [1] * 40, [1.0, 0.0] * 20, anchor=1, resamples=200)
    assert low[0] < rating[0] < high[0] and low[1] == high[1] == 1200.0
    with pytest.raises(ValueError, match="every player must play"):
        stats.elo(3, [0], [1], [1.0])


def test_a_league_rates_the_builtin_policy_above_untrained_runs_and_keeps_what_it_wrote(tmp_path, capsys):
    """Two untrained actors (one of each seat count) and the built-in policy, 10 games a pair:
    each player plays 20, every game won by one side is lost by the other, and the built-in
    policy, which returns the ball, is rated well above both. A second league into the same
    folder is refused without --force; a run of another game's sizes is refused by name."""
    one = _saved(tmp_path / "one-seat", TINY.replace(env="evojax/slimevolley"), 1)
    two = _saved(tmp_path / "two-seat", TINY.replace(env="evojax/slimevolley-2p"), 2)
    out = tmp_path / "league"
    rows = league.main([str(one), str(two), "--out", str(out), "--games", "10", "--resamples", "50"])
    by = {r["player"]: r for r in rows}
    assert set(by) == {"one-seat", "two-seat", "builtin"} and all(r["games"] == 20 for r in rows)
    assert sum(r["won"] for r in rows) == sum(r["lost"] for r in rows)
    assert rows[0]["player"] == "builtin" and by["builtin"]["elo"] == 1200.0 and by["builtin"]["won"] >= 18
    assert all(by["builtin"]["elo"] - by[n]["elo"] > 300 for n in ("one-seat", "two-seat"))
    written = {name: (out / name).read_bytes() for name in league.OUTPUTS}
    saved = json.loads(written["league.json"])
    assert saved["anchor"] == "builtin" and len(saved["pairs"]) == 6 and all(p["games"] == 5 for p in saved["pairs"])
    assert refused(league.main, [str(one), str(two), "--out", str(out)], capsys) and "--force" in capsys.readouterr().err
    assert {name: (out / name).read_bytes() for name in league.OUTPUTS} == written
    tennis = _saved(tmp_path / "tennis", TINY)
    assert refused(league.main, [str(tennis), "--out", str(tmp_path / "other")], capsys)
    assert "tennis: trained on tennis (a seat observes 24 and acts with 2)" in capsys.readouterr().err
    for argv, message in ((["--games", "3"], "--games=3: must be even"), (["--no-builtin"], "at least two players"),
                          (["--env", "tennis"], "a game of two seats")):
        assert refused(league.main, [str(one), "--out", str(tmp_path / "x"), *argv], capsys) and message in capsys.readouterr().err
