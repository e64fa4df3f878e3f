"""Experiment tracking for ``train`` and ``sweep`` (``--track tensorboard|wandb``): after every
chunk, per run, the 100-episode average, the episode scores, the losses and Q statistics, the
exploration noise scale, the greedy score and env steps/s; the config once.

TensorBoard writes event files under ``OUT/tensorboard`` through tensorboardX (extra
``tensorboard``); W&B (extra ``wandb``) runs offline, into ``OUT/wandb``, unless ``WANDB_MODE``
says otherwise. A sweep's runs share one writer, their tags prefixed by the run's name.
"""
from __future__ import annotations

import json
import os
from pathlib import Path

import numpy as np

from jaxddpg import noise
from jaxddpg.loop import window_average

KINDS = ("tensorboard", "wandb")
METRICS = ("critic_loss", "actor_loss", "q_mean", "q_max", "q_min", "alpha")


def chunk_scalars(chunk, i: int) -> dict[str, float]:
    """Run ``i``'s scalars of a ``runner.ChunkReport``: averages over the chunk's updates
    (per-agent learners: over agents too; the SAC family's temperature among them), its
    episodes' mean and best score, the moving average, the noise scale and (self-play) the
    Elo at the chunk's end, the greedy score and env steps/s."""
    log = chunk.log
    out = {}
    done = np.asarray(log.done[i], bool)
    out["avg100"] = float(window_average(np.asarray(chunk.carry.recent[i]), np.asarray(chunk.carry.episodes[i])))
    out["episodes"] = float(chunk.carry.episodes[i])
    if done.any():
        scores = np.asarray(log.score[i])[done]
        out |= {"episode_score_mean": float(scores.mean()), "episode_score_max": float(scores.max())}
    updated = np.asarray(log.updated[i], bool)
    if updated.any():
        out |= {k: float(np.mean(np.asarray(log.metrics[k][i])[updated])) for k in METRICS if k in log.metrics}
    if "elo" in log.metrics:  # self-play: the learner's rating against its pool at the chunk's end
        out["elo"] = float(np.asarray(log.metrics["elo"][i])[-1])
    exploration = getattr(chunk.carry.agent, "exploration", None)
    if isinstance(exploration, noise.Exploration):  # the built-in algorithms' noise
        h = lambda name: float(getattr(chunk.hyper, name)[i])
        out["noise_scale"] = h("ou_sigma") * float(noise.scale(np.asarray(exploration.step[i]), h("noise_decay"), h("noise_min")))
    greedy = float(chunk.greedy[0][i])
    if np.isfinite(greedy):
        out["greedy_score"] = greedy
    out["env_steps_per_second"] = float(chunk.stepped[i] / max(chunk.seconds, 1e-9))
    return out


class Tracker:
    """``tracker.runs(names)`` gives the ``on_chunk`` callback of one run set (``runner.run``),
    its runs logged under ``names``; ``close()`` flushes. Run sets tracked one after another
    (a sweep's groups) continue the step axis, which W&B needs to increase."""

    def __init__(self, kind: str, out: Path, config: dict):
        if kind not in KINDS:
            raise ValueError(f"--track {kind!r}: expected one of {KINDS}")
        self.kind, self._offset, self._last = kind, 0, 0
        out = Path(out)
        if kind == "tensorboard":
            try:
                from tensorboardX import SummaryWriter
            except ImportError:
                raise ImportError("--track tensorboard needs tensorboardX: pip install 'jaxddpg[tensorboard]'") from None
            self._writer = SummaryWriter(logdir=str(out / "tensorboard"))
            self._writer.add_text("config", "```\n" + json.dumps(config, indent=2) + "\n```", 0)
        else:
            try:
                import wandb
            except ImportError:
                raise ImportError("--track wandb needs wandb: pip install 'jaxddpg[wandb]'") from None
            (out / "wandb").mkdir(parents=True, exist_ok=True)
            self._run = wandb.init(project=os.environ.get("WANDB_PROJECT", "jaxddpg"), dir=str(out), config=config,
                                   mode=os.environ.get("WANDB_MODE", "offline"), reinit="create_new")

    def runs(self, names: list[str]):
        """The callback for a run set whose run ``i`` is logged as ``names[i]/<scalar>`` (a
        lone run: ``names == [""]``, plain tags)."""
        self._offset = self._last
        tag = lambda i, name: f"{names[i]}/{name}" if names[i] else name

        def on_chunk(chunk) -> None:
            step = self._offset + int(chunk.steps_done)
            self._last = step
            rows = {}
            for i in range(len(names)):
                rows |= {tag(i, k): v for k, v in chunk_scalars(chunk, i).items()}
                if self.kind == "tensorboard":  # each episode's score at the env step it ended
                    done = np.asarray(chunk.log.done[i], bool)
                    at = step - done.shape[0] + 1 + np.nonzero(done)[0]
                    for s, score in zip(at, np.asarray(chunk.log.score[i])[done]):
                        self._writer.add_scalar(tag(i, "episode_score"), float(score), int(s))
            if self.kind == "tensorboard":
                for name, value in rows.items():
                    self._writer.add_scalar(name, value, step)
                self._writer.flush()
            else:
                self._run.log(rows, step=step)

        return on_chunk

    def close(self) -> None:
        if self.kind == "tensorboard":
            self._writer.close()
        else:
            self._run.finish()


def make(kind: str | None, out: Path, config: dict) -> Tracker | None:
    """A Tracker, or None when ``kind`` is None (no tracking)."""
    return None if kind is None else Tracker(kind, out, config)
