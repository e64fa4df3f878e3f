"""Two XLA CPU devices for the whole suite, so the sharded code path runs in every test that
goes through ``jaxddpg.runner`` (set before any test touches a JAX backend)."""
from jaxddpg.devices import use_cpu_cores

use_cpu_cores(2)
