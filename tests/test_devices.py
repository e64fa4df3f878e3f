"""Where runs execute: the device count follows the cores a process may use, and a lone run
keeps to one core (each in a fresh process: both act before JAX starts)."""
import json
import subprocess
import sys

from jaxddpg.devices import keep_to_one_core, usable_cores

PROBE = """
import json, os, sys
from jaxddpg.devices import keep_to_one_core, use_cpu_cores
if sys.argv[1] == "mask":
    os.sched_setaffinity(0, {min(os.sched_getaffinity(0))})
core = keep_to_one_core() if sys.argv[1] == "lone" else None
use_cpu_cores()
import jax
print(json.dumps({"core": core, "mask": sorted(os.sched_getaffinity(0)), "devices": jax.device_count(),
                  "again": keep_to_one_core()}))
"""


def _probe(mode: str) -> dict:
    out = subprocess.run([sys.executable, "-c", PROBE, mode], capture_output=True, text=True, timeout=120, check=True)
    return json.loads(out.stdout.strip().splitlines()[-1])


def test_a_lone_run_keeps_to_one_core_with_one_device():
    r = _probe("lone")
    if usable_cores() > 1:
        assert r["mask"] == [r["core"]]
    else:  # one core already: nothing to choose
        assert r["core"] is None and len(r["mask"]) == 1
    assert r["devices"] == 1
    assert r["again"] is None  # JAX has started: nothing changes any more


def test_devices_follow_the_cores_a_process_may_use():
    assert _probe("free")["devices"] == usable_cores()
    assert _probe("mask")["devices"] == 1  # as under taskset -c 0: not two devices on one core


def test_nothing_changes_once_jax_has_started():
    import os

    before = os.sched_getaffinity(0)
    assert keep_to_one_core() is None  # conftest started the backends
    assert os.sched_getaffinity(0) == before


def test_a_run_meant_for_an_accelerator_is_left_alone():
    import os

    code = "from jaxddpg.devices import keep_to_one_core; import os; print(keep_to_one_core(), len(os.sched_getaffinity(0)))"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120, check=True,
                         env=os.environ | {"JAX_PLATFORMS": "cuda"})
    assert out.stdout.split() == ["None", str(usable_cores())]
