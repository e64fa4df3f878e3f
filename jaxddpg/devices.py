"""Where runs execute: one XLA device per CPU core, and the ``runs`` mesh axis over devices.

XLA's intra-op threading gains little on matrices as small as DDPG's (512 x 64), so a CPU is
faster as one XLA host device per core, each running its own share of the independent runs.
The same mesh code shards runs over GPUs, and over hosts after ``jax.distributed.initialize``.
"""
from __future__ import annotations

import importlib.metadata
import importlib.util
import os
import time

import jax
import numpy as np
from jax.sharding import Mesh, NamedSharding, PartitionSpec

AXIS = "runs"


def use_cpu_cores(count: int | None = None) -> bool:
    """Asks JAX for one CPU device per core (default: the cores this process may run on).

    Must run before JAX creates its backends (the first array op or ``jax.devices()``); after
    that it changes nothing and returns False. Entry points (train, sweep, benchmarks) call it;
    library users may call it first thing. A count already set by the user is kept. Under
    ``taskset -c 0`` that is one device: two devices sharing one core ran a DDPG step ~1.5x
    slower than one (their thread pools contend for the core)."""
    count = count or usable_cores()
    if "xla_force_host_platform_device_count" in os.environ.get("XLA_FLAGS", ""):
        return False
    if jax.config.jax_num_cpu_devices not in (-1, None):  # set by the user
        return False
    try:
        jax.config.update("jax_num_cpu_devices", count)
    except RuntimeError:  # backends already initialised
        return False
    return True


def usable_cores() -> int:
    """The CPU cores this process may run on (its affinity mask, where the OS has one)."""
    try:
        return len(os.sched_getaffinity(0)) or 1
    except AttributeError:  # not Linux
        return os.cpu_count() or 1


def keep_to_one_core() -> int | None:
    """Restricts this process to one CPU core, the idlest it may use, for a lone run.

    XLA:CPU hands a step's operations to a pool of worker threads, one per core; one run's
    operations then hop between cores, and each hop fetches the activations from the other
    core's cache. A pool created on one core keeps the run on it: a default DDPG env step
    ~980 -> ~830 us on a 2-core Intel Xeon. Must run before JAX creates its backends (a pool
    pinned after it is made contends with itself, ~1.25x slower); ``compile_on_every_core``
    then lets compiles use the other cores. Returns the core, or None where nothing changed:
    one core already, JAX already started, an accelerator plugin installed or another
    platform asked for, or no affinity calls (not Linux)."""
    from jax._src import xla_bridge

    platform = (jax.config.jax_platforms or "").split(",")[0]
    if platform not in ("", "cpu") or (not platform and _accelerator_installed()):
        return None  # the run goes to an accelerator (or may)
    if not hasattr(os, "sched_setaffinity") or xla_bridge.backends_are_initialized():
        return None
    cores = sorted(os.sched_getaffinity(0))
    if len(cores) < 2:
        return None
    core = _idlest(cores)
    _set_mask(os.listdir("/proc/self/task"), {core})  # threads made later inherit the main thread's mask
    _PINNED["from"] = set(cores)
    return core


_PINNED: dict = {}  # the cores keep_to_one_core took this process from
_COMPUTE_POOL = "tf_XLAEigen"  # the name XLA:CPU gives the threads that run a program's operations


def compile_on_every_core() -> int:
    """After ``keep_to_one_core``, gives every thread but XLA:CPU's compute pool its cores back.

    Creates the backends (so call it after ``use_cpu_cores``), whose pool then holds one
    thread on the chosen core. The threads XLA compiles on are made later, from the main
    thread's mask: left on one core they made a cold compile ~1.5x slower (the default
    config's training program in 5.6 s against 3.6 s freed, on a 2-core Intel Xeon), and
    freed, a step runs as fast as before (the run's operations stay on the pool's thread).
    Returns how many threads were given back: 0 where keep_to_one_core changed nothing or
    the pool is not found under its name (another JAX version), which leaves the process on
    its one core."""
    if not _PINNED:
        return 0
    jax.devices()
    threads = {t: _name(t) for t in os.listdir("/proc/self/task")}
    if not any(name.startswith(_COMPUTE_POOL) for name in threads.values()):
        return 0
    return _set_mask([t for t, name in threads.items() if not name.startswith(_COMPUTE_POOL)], _PINNED.pop("from"))


def _name(thread: str) -> str:
    try:
        with open(f"/proc/self/task/{thread}/comm") as f:
            return f.read().strip()
    except OSError:  # a thread that ended meanwhile
        return ""


def _set_mask(threads, cores: set[int]) -> int:
    """Sets the affinity of ``threads`` (ids, as /proc/self/task names them); returns how many took it."""
    done = 0
    for thread in threads:
        try:
            os.sched_setaffinity(int(thread), cores)
            done += 1
        except OSError:  # a thread that ended meanwhile
            pass
    return done


def _accelerator_installed() -> bool:
    """Whether a JAX plugin (CUDA, ROCm...) or libtpu is installed, so JAX may pick a GPU or TPU."""
    return any(True for _ in importlib.metadata.entry_points(group="jax_plugins")) or importlib.util.find_spec("libtpu") is not None


def _idlest(cores: list[int], seconds: float = 0.05) -> int:
    """The core of ``cores`` with the most idle time over ``seconds`` (/proc/stat), ties
    broken by the process id, so processes started together spread out."""
    def idle() -> dict[int, int]:
        out = {}
        for line in open("/proc/stat").read().splitlines():
            name, *fields = line.split()
            if name.startswith("cpu") and name[3:].isdigit():
                out[int(name[3:])] = int(fields[3]) + int(fields[4])  # idle + iowait
        return out

    try:
        before = idle()
        time.sleep(seconds)
        after = idle()
    except (OSError, ValueError, IndexError):
        return cores[os.getpid() % len(cores)]
    gain = {c: after.get(c, 0) - before.get(c, 0) for c in cores}
    best = max(gain.values())
    ties = [c for c in cores if gain[c] == best]
    return ties[os.getpid() % len(ties)]


def unroll_threefry_on_cpu() -> bool:
    """Lowers JAX's threefry hash on CPU unrolled, as on GPU and TPU (the same bits).

    On CPU, JAX lowers it as a rolled 5-iteration loop, and XLA:CPU runs each iteration's
    ops one by one: every random draw of a training step (the replay indices, the noise,
    the key splits) then costs tens of microseconds, about 10% of a DDPG step. The unrolled
    form is one fused kernel. This changes a lowering rule for the whole process, so only
    ``set_up_process`` (the command lines) calls it. It uses a JAX internal; where that is
    missing (another JAX version), nothing changes but the speed. Returns whether it applied."""
    try:
        from jax._src.interpreters import mlir
        from jax._src.random import threefry2x32 as threefry

        mlir.register_lowering(threefry.threefry2x32_p, threefry._threefry2x32_lowering_rule, platform="cpu")
    except (ImportError, AttributeError):
        return False
    return True


def threefry_unrolled() -> bool:
    """Whether this process lowers threefry unrolled on CPU (``unroll_threefry_on_cpu``): the
    same bits either way, but another program, so the kept programs' key holds it."""
    try:
        from jax._src.interpreters import mlir
        from jax._src.random import threefry2x32 as threefry

        entry = mlir._platform_specific_lowerings["cpu"].get(threefry.threefry2x32_p)
        return getattr(entry, "rule", None) is threefry._threefry2x32_lowering_rule
    except (ImportError, AttributeError, KeyError):
        return False


def use_cpu_lowerings() -> None:
    """The command lines' CPU lowerings, for the rest of the process: the unrolled threefry,
    and Cholesky factors in XLA's ops (``jaxddpg.cholesky``: jaxlib's LAPACK call can hang
    a batch of Brax envs)."""
    from jaxddpg import cholesky

    unroll_threefry_on_cpu()
    cholesky.inline_on_cpu()


def set_up_process(one_core: bool = False) -> None:
    """What the command lines apply to their own process before training: with ``one_core``,
    ``keep_to_one_core`` (compiles still on every core); one CPU device per usable core;
    ``use_cpu_lowerings``. Process-wide, so a library caller opts in by calling it, first
    thing (before JAX starts, for the device layout and the core)."""
    if one_core:
        keep_to_one_core()
    use_cpu_cores()
    use_cpu_lowerings()
    if one_core:
        compile_on_every_core()


def runs_sharding(runs: int) -> tuple[NamedSharding, int]:
    """A sharding of a leading runs axis over the devices, and the padded number of runs.

    Uses min(runs, devices) devices; runs are padded up to a multiple of that count (the extra
    runs repeat the last one and are dropped by the caller)."""
    if runs < 1:
        raise ValueError(f"need at least one run, got {runs}")
    devices = jax.devices()[: min(runs, jax.device_count())]
    mesh = Mesh(np.array(devices), (AXIS,))
    padded = -(-runs // len(devices)) * len(devices)
    return NamedSharding(mesh, PartitionSpec(AXIS)), padded


def default_vmap_width() -> int | None:
    """Runs vmapped together per device: all of them on accelerators, one at a time on CPU
    (where vmapping DDPG's small matrices gains nothing, and a run's numbers would otherwise
    depend on how many runs share its device)."""
    return 1 if jax.default_backend() == "cpu" else None
