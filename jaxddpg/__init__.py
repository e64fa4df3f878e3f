"""jaxddpg: pure-JAX, vectorised multi-agent actor-critic training (DDPG, TD3, MADDPG) for the
two-agent Tennis task and other multi-agent JAX envs."""
from jaxddpg.devices import unroll_threefry_on_cpu

unroll_threefry_on_cpu()  # the same random bits, faster on CPU (jaxddpg.devices)

from jaxddpg.agents import AGENTS, Agent, Spec  # noqa: E402
from jaxddpg.config import Config  # noqa: E402
from jaxddpg.loop import make_chunks, make_train  # noqa: E402

__all__ = ["AGENTS", "Agent", "Config", "Spec", "make_chunks", "make_train"]
