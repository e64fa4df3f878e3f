"""Where runs execute: one XLA device per CPU core, and the ``runs`` mesh axis over devices.

XLA's intra-op threading gains little on matrices as small as DDPG's (512 x 64), so a CPU is
faster as one XLA host device per core, each running its own share of the independent runs.
The same mesh code shards runs over GPUs, and over hosts after ``jax.distributed.initialize``.
"""
from __future__ import annotations

import os

import jax
import numpy as np
from jax.sharding import Mesh, NamedSharding, PartitionSpec

AXIS = "runs"


def use_cpu_cores(count: int | None = None) -> bool:
    """Asks JAX for one CPU device per core (default ``os.cpu_count()``).

    Must run before JAX creates its backends (the first array op or ``jax.devices()``); after
    that it changes nothing and returns False. Entry points (train, sweep, benchmarks) call it;
    library users may call it first thing. A count already set by the user is kept."""
    count = count or os.cpu_count() or 1
    if "xla_force_host_platform_device_count" in os.environ.get("XLA_FLAGS", ""):
        return False
    if jax.config.jax_num_cpu_devices not in (-1, None):  # set by the user
        return False
    try:
        jax.config.update("jax_num_cpu_devices", count)
    except RuntimeError:  # backends already initialised
        return False
    return True


def unroll_threefry_on_cpu() -> bool:
    """Lowers JAX's threefry hash on CPU unrolled, as on GPU and TPU (the same bits).

    On CPU, JAX lowers it as a rolled 5-iteration loop, and XLA:CPU runs each iteration's
    ops one by one: every random draw of a training step (the replay indices, the noise,
    the key splits) then costs tens of microseconds, about 10% of a DDPG step. The unrolled
    form is one fused kernel. This uses a JAX internal; where it is missing (another JAX
    version), nothing changes but the speed. Returns whether it applied."""
    try:
        from jax._src.interpreters import mlir
        from jax._src.random import threefry2x32 as threefry

        mlir.register_lowering(threefry.threefry2x32_p, threefry._threefry2x32_lowering_rule, platform="cpu")
    except (ImportError, AttributeError):
        return False
    return True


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
