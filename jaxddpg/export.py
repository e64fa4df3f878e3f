"""``python -m jaxddpg.export --run DIR``: the trained actor as a serialized ``jax.export``
artifact, which runs anywhere JAX does, without jaxddpg.

Writes ``DIR/policy.jax`` (the deterministic policy with its weights baked in, lowered for
CPU and CUDA, batch size symbolic) and ``DIR/policy.json`` (what it takes and returns). Load
it with ``jax.export.deserialize(bytearray(open(path, "rb").read())).call(obs)``: obs
(batch, agents, obs_size) float32 -> actions (batch, agents, action_size) in [-1, 1]; that
needs ``jax`` and ``flatbuffers`` (JAX's serialization format), nothing else. An existing
artifact is not overwritten without ``--force``.
"""
from __future__ import annotations

import json
import sys
from dataclasses import dataclass
from pathlib import Path

import jax
import jax.numpy as jnp
import tyro

from jaxddpg.artifacts import atomic_write
from jaxddpg.evaluate import load_policy
from jaxddpg.loop import build

PLATFORMS = ("cpu", "cuda")


@dataclass(frozen=True)
class Args:
    """Export a trained run's actor as a jax.export artifact."""

    run: Path
    """A folder written by python -m jaxddpg.train."""
    out: Path | None = None
    """Where to write the artifact (default RUN/policy.jax; its description goes beside it as .json)."""
    force: bool = False
    """Overwrite an existing artifact."""


def export_policy(config, actor_vars) -> tuple[bytes, dict]:
    """The serialized policy of ``actor_vars`` and its description."""
    parts = build(config)
    spec = parts.spec
    policy = jax.jit(lambda obs: parts.agent.policy(actor_vars, obs))
    (batch,) = jax.export.symbolic_shape("batch")
    shape = jax.ShapeDtypeStruct((batch, spec.num_agents, spec.obs_size), jnp.float32)
    exported = jax.export.export(policy, platforms=PLATFORMS)(shape)
    about = {"algorithm": config.algorithm, "env": config.env, "input": ["batch", spec.num_agents, spec.obs_size],
             "output": ["batch", spec.num_agents, spec.action_size], "dtype": "float32", "action_range": [-1.0, 1.0],
             "platforms": list(PLATFORMS), "jax_version": jax.__version__,
             "load": "jax.export.deserialize(bytearray(open(path, 'rb').read())).call(obs)"}
    return bytes(exported.serialize()), about


def main(argv: list[str] | None = None) -> Path:
    args = tyro.cli(Args, args=argv)
    out = Path(args.out) if args.out is not None else Path(args.run) / "policy.jax"
    try:
        if out.exists() and not args.force:
            raise FileExistsError(f"{out} exists; pass --force to overwrite it or --out to write elsewhere")
        config, actor_vars = load_policy(args.run)
    except (FileNotFoundError, FileExistsError, ValueError) as e:
        print(f"error: {e}", file=sys.stderr)
        raise SystemExit(2)
    blob, about = export_policy(config, actor_vars)
    out.parent.mkdir(parents=True, exist_ok=True)
    atomic_write(out, blob)
    atomic_write(out.with_suffix(".json"), json.dumps(about, indent=2) + "\n")
    print(f"wrote {out} ({len(blob) / 1024:.0f} KiB): obs {about['input']} -> actions {about['output']}")
    return out


if __name__ == "__main__":
    main()
