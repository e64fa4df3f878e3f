"""Where runs execute: the device count follows the cores a process may use, and a lone run
keeps to one core (each in a fresh process: both act before JAX starts)."""
import json
import os
import subprocess
import sys

from jaxddpg.devices import keep_to_one_core, usable_cores

PROBE = """
import json, os, sys
from jaxddpg.devices import compile_on_every_core, keep_to_one_core, use_cpu_cores
if sys.argv[1] == "mask":
    os.sched_setaffinity(0, {min(os.sched_getaffinity(0))})
core = keep_to_one_core() if sys.argv[1] == "lone" else None
use_cpu_cores()
pinned = sorted(os.sched_getaffinity(0))
freed = compile_on_every_core()
import jax
jax.jit(lambda x: x + 1)(1.0).block_until_ready()
pool = [sorted(os.sched_getaffinity(int(t))) for t in os.listdir("/proc/self/task")
        if open(f"/proc/self/task/{t}/comm").read().startswith("tf_XLAEigen")]
print(json.dumps({"core": core, "pinned": pinned, "mask": sorted(os.sched_getaffinity(0)), "pool": pool,
                  "devices": jax.device_count(), "freed": freed, "again": keep_to_one_core(),
                  "freed_again": compile_on_every_core()}))
"""


def _probe(mode: str) -> dict:
    out = subprocess.run([sys.executable, "-c", PROBE, mode], capture_output=True, text=True, timeout=120, check=True)
    return json.loads(out.stdout.strip().splitlines()[-1])


def test_a_lone_run_keeps_to_one_core_with_one_device_and_compiles_on_every_core():
    r = _probe("lone")
    if usable_cores() > 1:
        assert r["pinned"] == [r["core"]]
        assert r["pool"] == [[r["core"]]]  # the one thread that runs the program's operations
        assert r["mask"] == sorted(os.sched_getaffinity(0))  # the rest, compiles included, on every core
        assert r["freed"] > 0
    else:  # one core already: nothing to choose
        assert r["core"] is None and len(r["mask"]) == 1 and r["freed"] == 0
    assert r["devices"] == 1
    assert r["again"] is None and r["freed_again"] == 0  # JAX has started: nothing changes any more


def test_devices_follow_the_cores_a_process_may_use():
    free = _probe("free")
    assert free["devices"] == usable_cores() and free["freed"] == 0  # nothing was pinned, so nothing to free
    assert _probe("mask")["devices"] == 1  # as under taskset -c 0: not two devices on one core


def test_nothing_changes_once_jax_has_started():
    before = os.sched_getaffinity(0)
    assert keep_to_one_core() is None  # conftest started the backends
    assert os.sched_getaffinity(0) == before


def test_a_run_meant_for_an_accelerator_is_left_alone():
    code = "from jaxddpg.devices import keep_to_one_core; import os; print(keep_to_one_core(), len(os.sched_getaffinity(0)))"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120, check=True,
                         env=os.environ | {"JAX_PLATFORMS": "cuda"})
    assert out.stdout.split() == ["None", str(usable_cores())]


IMPORTS = """
import importlib, json, logging, os, pkgutil, sys, warnings

def ours(name):
    return name.split(".")[0] in ("jaxddpg", "envs")

def state():
    import gymnasium, jax
    from jax._src import xla_bridge
    from jax._src.interpreters import mlir
    return {"jax_config": {k: repr(v) for k, v in jax.config.values.items()},
            "cpu_lowerings": sorted(f"{p}:{id(e.rule)}" for p, e in mlir._platform_specific_lowerings["cpu"].items()),
            "environ": dict(os.environ), "threads": sorted(os.listdir("/proc/self/task")),
            "affinity": {t: sorted(os.sched_getaffinity(int(t))) for t in os.listdir("/proc/self/task")},
            "gymnasium": sorted(gymnasium.registry), "backends": xla_bridge.backends_are_initialized(),
            "warnings": repr(warnings.filters), "logging": logging.getLogger().level}

if sys.argv[1] == "list":  # what our modules import from other packages, in import order
    import envs, jaxddpg
    names = sorted({m.name for pkg in (jaxddpg, envs) for m in pkgutil.walk_packages(pkg.__path__, pkg.__name__ + ".")})
    for name in names:
        importlib.import_module(name)
    print(json.dumps({"ours": names, "theirs": [m for m in sys.modules if not ours(m) and m != "__main__"]}))
else:  # those first, then ours
    listed = json.loads(sys.argv[2])
    for name in listed["theirs"]:
        try:
            importlib.import_module(name)
        except Exception:  # a private module that does not import on its own
            pass
    before = state()
    for name in listed["ours"]:
        if name != "envs.adapters.gymnasium":
            importlib.import_module(name)
    after = state()
    importlib.import_module("envs.adapters.gymnasium")
    import gymnasium
    print(json.dumps({"changed": {k: [str(before[k]), str(after[k])] for k in before if before[k] != after[k]},
                      "gymnasium": sorted(set(gymnasium.registry) - set(before["gymnasium"]))}))
"""


def _imports(*args: str) -> dict:
    env = {k: v for k, v in os.environ.items() if not k.startswith("JAX_")}  # not the suite's cache settings
    done = subprocess.run([sys.executable, "-c", IMPORTS, *args], capture_output=True, text=True, timeout=300, env=env)
    assert done.returncode == 0, done.stderr
    return json.loads(done.stdout.splitlines()[-1])


def test_importing_every_module_changes_nothing_process_wide():
    """Every module of jaxddpg and envs, imported in a fresh process after the other
    packages they import: JAX's config, its CPU lowering rules, the environment, the threads
    and their cores, whether JAX's backends started, Gymnasium's registry, warnings and
    logging are as before. Only the Gymnasium adapter registers its env."""
    listed = _imports("list")
    assert {"jaxddpg.train", "jaxddpg.sweep", "jaxddpg.runner", "envs.adapters.pettingzoo", "envs.mpe"} <= set(listed["ours"])
    out = _imports("check", json.dumps(listed))
    assert out["changed"] == {}
    assert out["gymnasium"] == ["jaxddpg/Tennis-v0"]
