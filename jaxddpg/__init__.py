"""jaxddpg: pure-JAX vectorised DDPG for the two-agent Tennis task."""
from jaxddpg.config import Config
from jaxddpg.ddpg import Hyper
from jaxddpg.loop import make_chunks, make_train

__all__ = ["Config", "Hyper", "make_chunks", "make_train"]
