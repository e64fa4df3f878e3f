"""Searches beyond grids: search spaces on the traced fields, and Optuna studies whose trials
train as one compiled batch, refilled in place (jaxddpg.optuna_search)."""
import csv

import jax
import numpy as np
import optuna
import pytest
from optuna.trial import TrialState

from jaxddpg import optuna_search, pbt, space, sweep
from jaxddpg.loop import task_of
from jaxddpg.runner import _Program, run
from shared import GRID, TINY, refused

STUDY_GRID = [f"--grid={g}" for g in GRID if not g.startswith("eval_episodes")] + ["--grid=eval_episodes=2"]
"""TINY with a greedy evaluation after each chunk: the study's config."""
SELF_PLAY = TINY.replace(env="tennis-competitive", opponent="pool")


def _study(**changes) -> optuna_search.Study:
    config = TINY.replace(eval_episodes=2)
    return optuna_search.Study(config, space.parse(["lr_actor", "tau=0.01:0.1"], config), **{"trials": 5, "batch": 2} | changes)


@pytest.mark.parametrize("items, message", [
    (["hidden"], "hidden: a static field"),
    (["gamma=0:1:log"], "a log scale needs LOW > 0"),
    (["gamma=0.9"], "expected LOW:HIGH"),
    (["gamma=0.99:0.9"], "needs finite LOW < HIGH"),
    (["gamma=0.5:2"], "gamma=0.5:2: Config.gamma=2.0: must be in [0, 1]"),
    (["target_noise"], "target_noise: read with algorithm=td3 only"),
    (["tau_early_below"], "declares no range"),
    (["pool_swap_every=0:10.5"], "LOW and HIGH must be whole"),
    (["pool_swap_every=0:1000"], "pool_swap_every: read with opponent=pool only"),
    (["lr_actor", "lr-actor"], "lr_actor given twice"),
    (["nope"], "unknown config field 'nope'"),
])
def test_bad_spaces_are_refused_with_the_reason(items, message):
    config = SELF_PLAY if "whole" in message else TINY
    with pytest.raises(ValueError, match=message.replace("[", r"\[").replace("]", r"\]")):
        space.parse(items, config)


def test_the_default_space_is_every_declared_range_the_runs_read():
    ddpg, sac = space.parse([], TINY), space.parse([], TINY.for_algorithm("sac"))
    assert {"lr_actor", "tau", "ou_sigma"} <= set(ddpg) and "alpha_init" not in ddpg and "per_alpha" not in ddpg
    assert "alpha_init" in sac and "ou_sigma" not in sac
    assert ddpg["lr_actor"] == space.Dimension(1e-5, 1e-2, True)


@pytest.mark.parametrize("argv, message", [
    (["--search", "optuna", "--seeds", "2"], "--seeds does not apply to --search optuna"),
    (["--trials", "4"], "--trials does not apply to --search grid"),
    (["--search", "optuna", "--trials", "0"], "--trials=0: must be an integer >= 1"),
    (["--search", "optuna", "--grid", "tau=1e-3,1e-2"], "--grid tau has several values"),
    (["--search", "optuna", "--space", "batch_size"], "batch_size: a static field"),
    (["--search", "optuna", "--grid", "env=jaxmarl/MPE_simple_tag_v3"], "has no solve target; use --objective greedy"),
    (["--search", "optuna", "--objective", "greedy", "--grid", "eval_episodes=0"], "needs eval_episodes > 0"),
])
def test_the_cli_refuses_a_bad_study_in_one_line(argv, message, tmp_path, capsys):
    assert refused(sweep.main, argv + ["--out", str(tmp_path / "s"), "--total-steps", "300", "--no-progress"], capsys)
    err = capsys.readouterr().err
    assert message in err and err.count("\n") == 1
    assert not (tmp_path / "s" / optuna_search.STORAGE).exists()


def test_a_study_trains_its_trials_in_one_batch_and_each_gets_its_lone_run_numbers(tmp_path):
    """Five trials, two places: each finished trial hands its place to the next, with no
    recompile, and every trial (the refills too) logs what a run of its settings and seed logs
    alone. The same study again gives the same trials."""
    study = _study()
    compiled = sum(len(p._compiled) for p in _Program._cache.values())
    s = optuna_search.search(study, tmp_path / "a", progress=False)
    trials = s.get_trials()
    assert [t.state for t in trials] == [TrialState.COMPLETE] * 5
    assert sum(len(p._compiled) for p in _Program._cache.values()) <= compiled + 1  # the one chunk program
    for t in (trials[0], trials[4]):  # one of the first batch, and a refill
        alone = run(study.config.replace(**t.params), np.asarray(jax.random.PRNGKey(t.number))[None], progress=False,
                    stop_when_solved=True)
        summary, _, _ = alone.summary_of(0, task_of(study.config))
        assert t.user_attrs["seed"] == t.number
        for k in ("episodes", "max_avg100", "final_greedy_score", "env_steps"):
            assert t.user_attrs[k] == summary[k], k
        assert t.value == pytest.approx(300 + max(0.5 - summary["max_avg100"], 0.0))  # censored: budget + shortfall
    again = optuna_search.search(study, tmp_path / "b", progress=False).get_trials()
    assert [(t.params, t.value) for t in again] == [(t.params, t.value) for t in trials]
    with open(tmp_path / "a" / "trials.csv") as f:
        rows = list(csv.DictReader(f))
    assert [int(r["trial"]) for r in rows] == list(range(5)) and (tmp_path / "a" / "history.png").stat().st_size > 0


def test_a_pruned_trial_hands_its_place_to_the_next_inside_the_running_batch(tmp_path, monkeypatch):
    """A pruner that prunes every trial whose value after a chunk is above the budget (every
    unsolved one): each trial stops after its first reported chunk, the batch's places go to
    the next trials, and the study ends with all of them told."""
    monkeypatch.setattr(optuna_search.optuna.pruners, "MedianPruner",
                        lambda **kw: optuna.pruners.ThresholdPruner(upper=300.0))
    seen = []
    real = optuna_search._Batch.__call__
    monkeypatch.setattr(optuna_search._Batch, "__call__", lambda self, chunk: seen.append(chunk.steps_done) or real(self, chunk))
    s = optuna_search.search(_study(), tmp_path / "p", progress=False)
    trials = s.get_trials()
    assert len(trials) == 5 and all(t.state == TrialState.PRUNED for t in trials)
    assert all(t.user_attrs["env_steps"] == 100 for t in trials)  # pruned after their first chunk
    assert seen == [100, 200, 300]  # one run set: the five trials in three chunks, two places


def test_a_compute_cap_stops_the_running_trials_and_starts_no_more(tmp_path):
    """Two places, 300 env steps the study may spend: after the second chunk the two trials
    have spent 400, so both stop there, told as pruned by the cap, and none of the other eight
    starts."""
    s = optuna_search.search(_study(trials=10, compute=300), tmp_path / "cap", progress=False)
    trials = s.get_trials()
    assert [t.state for t in trials] == [TrialState.PRUNED] * 2
    assert [(t.user_attrs["stopped"], t.user_attrs["env_steps"]) for t in trials] == [("compute", 200)] * 2
    assert optuna_search.spent(s) == 400


def test_a_killed_study_resumes_and_runs_its_running_trials_again(tmp_path):
    """A trial left running (the process died) is failed on resume and queued again with its
    settings and seed; the study then finishes its count of trials."""
    study = _study(trials=3)
    out = tmp_path / "k"
    out.mkdir()
    s = optuna_search.open_study(study, out)
    left = s.ask(study.distributions())
    left.set_user_attr("seed", left.number)
    s = optuna_search.search(study, out, progress=False)
    states = [t.state for t in s.get_trials()]
    assert states.count(TrialState.FAIL) == 1 and states.count(TrialState.COMPLETE) == 3
    rerun = s.get_trials()[1]
    assert rerun.params == left.params and rerun.user_attrs["seed"] == left.number
    assert optuna.load_study(study_name="jaxddpg", storage=f"sqlite:///{out / optuna_search.STORAGE}").best_trial is not None


def test_the_cli_runs_a_study_and_resumes_only_the_same_one(tmp_path, capsys):
    out = str(tmp_path / "c")
    argv = ["--search", "optuna", "--trials", "2", "--batch", "2", "--space", "lr_actor", "--objective", "greedy",
            "--total-steps", "300", "--out", out, "--no-progress", *STUDY_GRID]
    rows = sweep.main(argv)
    assert [r["state"] for r in rows] == ["complete", "complete"]
    assert sweep.main(argv) == rows  # done: resumed, nothing to run
    assert refused(sweep.main, [*argv[:-len(STUDY_GRID)], *STUDY_GRID, "--sampler", "random"], capsys)
    assert "holds a different sweep" in capsys.readouterr().err


POPULATION = TINY.replace(num_envs=8, total_steps=500)
"""TINY with 8 envs per member: a window of 100 episodes within a few hundred env steps."""


def _population(**changes):
    return pbt.Population(POPULATION, space.parse(["lr_actor", "tau"], POPULATION), **{"size": 4, "every": 100} | changes)


def test_pbt_copies_the_best_into_the_worst_explores_and_resumes_to_the_same_numbers(tmp_path, monkeypatch):
    """At each PBT step the ready members are ranked by their 100-episode average: the worst
    takes a top member's agent (``runner.Exploit``, checked in test_agents.py), and its values
    become the donor's scaled by 0.8 or 1.2 within range (no redraws here). Killed after the
    lineage of a step was written but before its checkpoint, the population resumes to the
    uninterrupted numbers and lineage."""
    pop = _population(resample=0.0)
    whole = pbt.train(pop, tmp_path / "whole", progress=False, checkpoint_seconds=0.0)
    assert sorted({r["step"] for r in whole.lineage}) == [100, 200, 300, 400]  # none after the last chunk
    changed = [r for r in whole.lineage if r["donor"] != ""]
    assert changed, "no member was ready: the test's population checks nothing"
    for r in changed:
        rows = {x["member"]: x for x in whole.lineage if x["step"] == r["step"]}
        ready = {m: x["fitness"] for m, x in rows.items() if x["ready"]}
        assert ready[r["donor"]] == max(ready.values()) and ready[r["member"]] == min(ready.values())
        for k, d in pop.space.items():  # the donor is not changed in the step it gives
            assert any(r[k] == d.clip(rows[r["donor"]][k] * f) for f in (0.8, 1.2)), (r, k)
    assert whole.members[0]["env_steps"] == 500 and len(whole.members) == 4

    cut = tmp_path / "cut"
    real = pbt._Steps.__call__

    def killed(self, chunk):
        answer = real(self, chunk)
        if chunk.steps_done == 300:
            raise KeyboardInterrupt  # lineage.csv has step 300; the checkpoint holds 200
        return answer

    monkeypatch.setattr(pbt._Steps, "__call__", killed)
    with pytest.raises(KeyboardInterrupt):
        pbt.train(pop, cut, progress=False, checkpoint_seconds=0.0)
    monkeypatch.setattr(pbt._Steps, "__call__", real)
    resumed = pbt.train(pop, cut, progress=False, checkpoint_seconds=0.0)
    assert resumed.result.resumed_from == 200
    assert resumed.lineage == whole.lineage
    for a, b in zip(resumed.members, whole.members):
        assert {k: v for k, v in a.items() if "seconds" not in k and k != "env_steps_per_second"} == \
               {k: v for k, v in b.items() if "seconds" not in k and k != "env_steps_per_second"}


@pytest.mark.parametrize("changes, message", [
    ({"size": 1}, "--population 1: needs at least 2 members"),
    ({"every": 150}, "--pbt-every 150: must be a positive multiple of chunk_steps=100"),
    ({"fitness": "greedy"}, "--pbt-fitness greedy needs eval_episodes > 0"),
    ({"replay": "mine"}, "--pbt-replay mine: expected one of"),
])
def test_bad_populations_are_refused_with_the_reason(changes, message):
    with pytest.raises(ValueError, match=message):
        _population(**changes)


@pytest.mark.parametrize("argv, message", [
    (["--search", "pbt", "--trials", "4"], "--trials does not apply to --search pbt"),
    (["--search", "optuna", "--population", "4"], "--population does not apply to --search optuna"),
    (["--space", "tau"], "--space does not apply to --search grid"),
    (["--search", "pbt", "--population", "1"], "--population=1: must be an integer >= 2"),
])
def test_the_cli_refuses_flags_of_another_search(argv, message, tmp_path, capsys):
    assert refused(sweep.main, argv + ["--out", str(tmp_path / "s"), "--total-steps", "300", "--no-progress"], capsys)
    assert message in capsys.readouterr().err
