"""JAX environments: the Unity ML-Agents v0.4 Tennis task (Udacity build)."""
from envs.tennis import Tennis, TennisPhysics
from envs.wrappers import AutoReset, make_vec_env

__all__ = ["AutoReset", "Tennis", "TennisPhysics", "make_vec_env"]

try:  # gymnasium.make("jaxddpg/Tennis-v0") after `import envs`, where Gymnasium is installed
    import gymnasium as _gymnasium  # noqa: F401
except ImportError:
    pass
else:
    from envs.adapters.gymnasium import register as _register

    _register()
