"""jaxddpg: pure-JAX, vectorised multi-agent actor-critic training (DDPG, TD3, MADDPG) for the
two-agent Tennis task and other multi-agent JAX envs."""
from jaxddpg.agents import AGENTS, Agent, Spec
from jaxddpg.config import Config
from jaxddpg.loop import make_chunks, make_train

__all__ = ["AGENTS", "Agent", "Config", "Spec", "make_chunks", "make_train"]
