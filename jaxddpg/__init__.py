"""jaxddpg: pure-JAX vectorised DDPG for the two-agent Tennis task."""
