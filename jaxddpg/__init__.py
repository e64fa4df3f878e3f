"""jaxddpg: pure-JAX, vectorised multi-agent actor-critic training (DDPG, TD3, MADDPG) for the
two-agent Tennis task and other multi-agent JAX envs.

Importing it changes nothing process-wide; ``jaxddpg.devices.set_up_process`` applies what
the command lines use (one CPU device per core, the unrolled threefry)."""
from jaxddpg.agents import AGENTS, Agent, Spec
from jaxddpg.config import Config
from jaxddpg.loop import make_chunks, make_train

__all__ = ["AGENTS", "Agent", "Config", "Spec", "make_chunks", "make_train"]
