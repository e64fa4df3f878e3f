"""The algorithms: each one module that builds an ``Agent``, and one line here.

``AGENTS[name](config, spec) -> Agent``; ``Config.algorithm`` picks one.
"""
from jaxddpg.agents import ddpg, independent, maddpg, td3
from jaxddpg.agents.base import Agent, Spec

AGENTS = {
    "ddpg": ddpg.make,
    "ddpg-independent": independent.make,
    "maddpg": maddpg.make,
    "td3": td3.make,
}

__all__ = ["AGENTS", "Agent", "Spec"]
