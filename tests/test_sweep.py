"""The sweep: grid parsing and grouping, outputs, resuming, and a sweep over two processes
(one run set sharded over the devices: tests/test_agents.py)."""
import csv
import json
import signal
import socket
import subprocess
import sys
import time

import numpy as np
import pytest

from jaxddpg.config import Config
from jaxddpg.grid import expand, parse_grid
from jaxddpg.sweep import Args, sweep
from jaxddpg.sweep import main as sweep_cli
from shared import GRID, refused

BASE = Config(buffer_size=2048)


@pytest.mark.parametrize(
    "items, message",
    [(["lr=1e-3"], "unknown config field 'lr'"), (["tau=abc"], "cannot read 'abc'"),
     (["lr_actor=1e-3,-1"], r"Config\.lr_actor=-1"), (["tau"], "expected key=value"),
     (["hidden=64x0"], r"Config\.hidden="), (["tau=0.1", "tau=0.2"], "given twice"),
     (["batch_size=4096"], r"Config\.batch_size=4096"), (["norm=group"], r"Config\.norm='group'"),
     (["total_steps=2.5"], "expected an integer"), (["tau=0.1,0.1"], "repeated value")],
)
def test_bad_grids_are_refused_with_the_reason(items, message):
    with pytest.raises(ValueError, match=message):
        parse_grid(items, BASE)


def test_static_fields_make_groups_and_traced_fields_share_one():
    grid = parse_grid(["tau=0.01,0.02", "hidden=16x16,32x32", "lr-actor=1e-3,5e-4", "batch_size=64"], BASE)
    assert grid["hidden"] == [(16, 16), (32, 32)] and grid["lr_actor"] == [1e-3, 5e-4]
    groups = expand(grid, BASE)
    assert [g.static for g in groups] == [{"hidden": (16, 16), "batch_size": 64}, {"hidden": (32, 32), "batch_size": 64}]
    assert all(len(g.settings) == 4 for g in groups)  # tau x lr_actor, vmapped in one program
    assert groups[1].config.hidden == (32, 32) and groups[1].config.batch_size == 64


def test_algorithms_are_compiled_groups_and_their_own_traced_fields_are_checked():
    grid = parse_grid(["algorithm=ddpg,td3,maddpg", "tau=0.01,0.02"], BASE)
    groups = expand(grid, BASE)
    assert [g.config.algorithm for g in groups] == ["ddpg", "td3", "maddpg"] and all(len(g.settings) == 2 for g in groups)
    assert "target_noise" in groups[1].config.hyper()._fields and "target_noise" not in groups[0].config.hyper()._fields
    expand(parse_grid(["algorithm=td3", "target_noise=0.1,0.3"], BASE), BASE)
    with pytest.raises(ValueError, match="target_noise=0.1: read with algorithm=td3 only, not with algorithm=ddpg"):
        expand(parse_grid(["algorithm=ddpg,td3", "target_noise=0.1,0.3"], BASE), BASE)
    # a field the runs do not read is refused even at its default value: two groups would be the same runs
    for items, why in ((["policy_delay=none"], "algorithm=td3/crossq only, not with algorithm=ddpg"),
                       (["algorithm=sac", "ou_sigma=0.3"], "algorithm=ddpg/ddpg-independent/maddpg/td3 only, not with algorithm=sac"),
                       (["algorithm=crossq", "tau=0.02"], "algorithm=ddpg/ddpg-independent/maddpg/td3/sac/masac only, not with algorithm=crossq"),
                       (["per_alpha=0.6"], "replay=prioritized only, not with replay=uniform"),
                       (["noise=gaussian", "ou_theta=0.15"], "noise=ou only, not with noise=gaussian")):
        with pytest.raises(ValueError, match=f"--grid sets {items[-1].partition('=')[0]}, which is read with {why}"):
            expand(parse_grid(items, BASE), BASE)
    with pytest.raises(ValueError, match="unknown algorithm"):
        parse_grid(["algorithm=ppo"], BASE)
    # an int field that may be None reads "none" as None, anything else as the int
    grid = parse_grid(["algorithm=td3", "policy_delay=none,3", "max_episode_steps=500"], BASE)
    assert grid["policy_delay"] == [None, 3] and grid["max_episode_steps"] == [500]


def test_a_grid_key_given_twice_on_the_command_line_is_refused_but_overrides_a_presets(tmp_path):
    with pytest.raises(ValueError, match="--grid tau given twice"):
        sweep(Args(grid=("tau=0.1,0.2", "tau=0.3"), out=tmp_path / "s"))
    assert not (tmp_path / "s").exists()
    from jaxddpg.sweep import _spec

    assert _spec(Args(preset="algorithms", grid=("algorithm=td3,maddpg",)))["grid"] == {"algorithm": ["td3", "maddpg"]}


def test_cli_refuses_a_bad_grid_before_compiling(tmp_path, capsys):
    assert refused(sweep_cli, ["--grid", "learning_rate=1", "--out", str(tmp_path / "s")], capsys)
    assert "unknown config field 'learning_rate'" in capsys.readouterr().err
    assert not (tmp_path / "s").exists()


def _results(path):
    """summary.csv without its clock columns (the runs' numbers must match; their timing won't)."""
    rows = list(csv.DictReader(path.open()))
    return [{k: v for k, v in r.items() if "second" not in k} for r in rows]


def test_sweep_writes_its_outputs_and_resumes_to_the_same_results(tmp_path):
    out = tmp_path / "sweep"
    # static fields first; both groups are programs other tests compile (the greedy evaluation's too)
    grid = tuple(g for g in GRID if not g.startswith("eval_episodes=")) + ("eval_episodes=0,2", "tau=0.01,0.02")
    args = Args(grid=grid, seeds=2, total_steps=300, out=out, progress=False)
    table = sweep(args)
    for name in ("sweep.json", "summary.csv", "aggregate.csv", "scores.npz", "curves.png", "solve.png"):
        assert (out / name).stat().st_size > 0, name
    rows = (out / "summary.csv").read_text().splitlines()
    assert len(rows) == 1 + 2 * 2 * 2 and rows[0].startswith(",".join(g.partition("=")[0] for g in grid) + ",seed")
    assert len(table) == 4 and all(r["runs"] == 2 for r in table)
    with np.load(out / "scores.npz") as z:
        assert z["scores"].shape[0] == 8 and np.all(z["episodes"] > 5)
    first = _results(out / "summary.csv")
    # Lose the second group (as if killed while it ran): the same command redoes only that one.
    (out / "groups" / "g1.npz").unlink()
    (out / "summary.csv").unlink()
    sweep(args)
    assert _results(out / "summary.csv") == first
    # Another sweep into the same folder is refused.
    with pytest.raises(FileExistsError, match="different sweep"):
        sweep(Args(grid=GRID + ("tau=0.05",), seeds=2, total_steps=300, out=out, progress=False))


def test_json_spec_records_the_resolved_grid(tmp_path):
    from jaxddpg.sweep import prepare, _spec

    out = tmp_path / "q"
    resumed, held = prepare(out, _spec(Args(grid=GRID + ("gamma=0.9,0.99",), seeds=1, total_steps=100)), force=False)
    assert not resumed
    held.close()
    spec = json.loads((out / "sweep.json").read_text())
    assert spec["grid"]["gamma"] == [0.9, 0.99] and spec["base"]["total_steps"] == 100 and spec["seeds"] == 1


def test_a_sweep_over_two_processes_equals_the_one_process_sweep(tmp_path):
    """jax.distributed with two local processes (one CPU device each): the multi-host path."""
    with socket.socket() as s:
        s.bind(("localhost", 0))
        port = s.getsockname()[1]
    grid = [a for g in GRID + ("tau=0.01,0.02",) for a in ("--grid", g)]
    cmd = [sys.executable, "-m", "jaxddpg.sweep", *grid, "--seeds", "2", "--total-steps", "200", "--no-progress",
           "--out", str(tmp_path / "multi"), "--coordinator", f"localhost:{port}", "--num-processes", "2"]
    procs = [subprocess.Popen(cmd + ["--process-id", str(i)], stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
             for i in range(2)]
    outputs = [p.communicate(timeout=300)[0] for p in procs]
    assert all(p.returncode == 0 for p in procs), [(p.returncode, out) for p, out in zip(procs, outputs)]
    sweep(Args(grid=GRID + ("tau=0.01,0.02",), seeds=2, total_steps=200, out=tmp_path / "one", progress=False))
    assert _results(tmp_path / "multi" / "summary.csv") == _results(tmp_path / "one" / "summary.csv")


def test_a_killed_sweep_resumes_mid_group_to_the_uninterrupted_results(tmp_path, capsys):
    grid = GRID + ("tau=0.01,0.02",)
    cmd = [sys.executable, "-m", "jaxddpg.sweep", *[a for g in grid for a in ("--grid", g)], "--seeds", "2",
           "--total-steps", "1500", "--no-progress", "--checkpoint-seconds", "0", "--out", str(tmp_path / "cut")]
    proc = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    ckpt_file = tmp_path / "cut" / "groups" / "g0.ckpt.npz"
    deadline = time.time() + 240
    while not ckpt_file.exists() and time.time() < deadline and proc.poll() is None:
        time.sleep(0.02)
    proc.send_signal(signal.SIGKILL)
    proc.wait()
    assert proc.returncode == -signal.SIGKILL and not (tmp_path / "cut" / "summary.csv").exists()
    capsys.readouterr()
    sweep_cli(cmd[3:])  # resumed in this process
    assert "(resumed)" in capsys.readouterr().out
    sweep(Args(grid=grid, seeds=2, total_steps=1500, out=tmp_path / "whole", progress=False))
    assert _results(tmp_path / "cut" / "summary.csv") == _results(tmp_path / "whole" / "summary.csv")
    with np.load(tmp_path / "cut" / "scores.npz") as a, np.load(tmp_path / "whole" / "scores.npz") as b:
        np.testing.assert_array_equal(a["scores"], b["scores"])


def test_the_quick_preset_is_the_fast_config_stopping_once_solved():
    """The main command's preset: what benchmarks.quick_preset measured (docs/results.md)."""
    from jaxddpg.artifacts import config_dict
    from jaxddpg.config import FAST
    from jaxddpg.sweep import _spec

    spec = _spec(Args(preset="quick"))
    assert spec["seeds"] == 4 and spec["stop_when_solved"] and spec["grid"] == {}
    assert spec["base"] == config_dict(Config(**FAST).replace(total_steps=60_000), set_only=True)


def test_a_grid_over_algorithms_gives_each_its_own_defaults_through_the_saved_spec():
    """sweep.json keeps only the fields someone set, so a resumed grid over algorithms
    rebuilds each algorithm at its own defaults, not the first one's."""
    import json

    from jaxddpg.sweep import _groups, _spec

    spec = json.loads(json.dumps(_spec(Args(grid=("algorithm=ddpg,td3,sac", "lr_critic=5e-4"), total_steps=2000))))
    configs = {g.config.algorithm: g.config.replace(**setting) for g in _groups(spec) for setting in g.settings}
    for name, c in configs.items():
        assert c == Config(algorithm=name, total_steps=2000, lr_critic=5e-4)
    assert configs["ddpg"].ou_sigma != configs["td3"].ou_sigma and configs["ddpg"].tau != configs["sac"].tau
