"""Two XLA CPU devices for the whole suite, so the sharded code path runs in every test that
goes through ``jaxddpg.runner`` (set before any test touches a JAX backend).

The suite compiles the same tiny programs in many tests and in the subprocesses some tests
start, so it shares one persistent XLA compilation cache, new for each session (a cached
executable is the one that would be compiled: the numbers do not change). It keeps the
programs that take half a second or more to compile: the thousand-odd one-op programs of
eager calls cost more to write and look up than to compile again."""
import atexit
import os
import shutil
import tempfile

_cache = tempfile.mkdtemp(prefix="jaxddpg-tests-xla-")
atexit.register(shutil.rmtree, _cache, ignore_errors=True)
os.environ.setdefault("JAX_COMPILATION_CACHE_DIR", _cache)
os.environ.setdefault("JAX_PERSISTENT_CACHE_MIN_COMPILE_TIME_SECS", "0.5")

from jaxddpg.devices import use_cpu_cores, use_cpu_lowerings  # noqa: E402

use_cpu_cores(2)
use_cpu_lowerings()  # as the command lines run, so a CLI called in-process changes nothing here

import jax  # noqa: E402

jax.devices()  # start the backends now, so a test that calls a CLI's main in-process never re-lays this process out
