"""The algorithms: each one module that builds an ``Agent``, and one line here.

``AGENTS[name](config, spec) -> Agent``; ``Config.algorithm`` picks one.
"""
from jaxddpg.agents import crossq, ddpg, independent, maddpg, masac, sac, td3
from jaxddpg.agents.base import Agent, Spec

AGENTS = {
    "ddpg": ddpg.make,
    "ddpg-independent": independent.make,
    "maddpg": maddpg.make,
    "td3": td3.make,
    "sac": sac.make,
    "masac": masac.make,
    "crossq": crossq.make,
}
SAMPLING = ("sac", "masac", "crossq")
"""The algorithms that explore by sampling their own policy: they read no noise settings."""
TARGETLESS = ("crossq",)
"""The algorithms without target networks: they read no tau."""
SHARED = ("ddpg", "td3", "sac", "crossq")
"""The algorithms whose one learner drives every agent (it samples agent transitions): the
ones that can play against past selves of itself (``Config.opponent``)."""

__all__ = ["AGENTS", "SAMPLING", "SHARED", "TARGETLESS", "Agent", "Spec"]
