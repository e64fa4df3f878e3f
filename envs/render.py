"""Headless rendering of Tennis rollouts (Pillow): RGB frames and GIFs.

Rendering runs on the host, after the rollout: pass the stacked ``TennisPhysics`` of one env
(leading time axis), e.g. the ``pipeline_state`` collected by a ``lax.scan``.
"""
from __future__ import annotations

from pathlib import Path

import jax
import numpy as np
from PIL import Image, ImageDraw

from envs import tennis as T

X_RANGE = (-13.73, 13.73)
Y_RANGE = (-3.75, 9.0)
COLORS = {
    "sky": (235, 242, 250),
    "floor": (96, 160, 96),
    "net": (60, 60, 60),
    "wall": (150, 150, 160),
    "racket": ((40, 90, 200), (200, 60, 50)),
    "ball": (235, 200, 30),
}


def render_frames(physics: T.TennisPhysics, width: int = 480) -> np.ndarray:
    """RGB frames (T, H, W, 3) uint8 of one env's trajectory (T stacked states)."""
    ps = jax.tree.map(np.asarray, physics)
    if ps.ball_pos.ndim != 2 or ps.racket_pos.shape[1:] != (2, 2):
        raise ValueError(
            "render_frames expects one env's states stacked over time: ball_pos (T, 2), "
            f"racket_pos (T, 2, 2); got {ps.ball_pos.shape} and {ps.racket_pos.shape}"
        )
    corners = np.asarray(jax.vmap(T.racket_corners)(ps.racket_pos))
    return np.stack([_draw(ps.ball_pos[t], corners[t], width) for t in range(ps.ball_pos.shape[0])])


def _draw(ball_pos: np.ndarray, corners: np.ndarray, width: int) -> np.ndarray:
    scale = width / (X_RANGE[1] - X_RANGE[0])
    height = int(round((Y_RANGE[1] - Y_RANGE[0]) * scale))

    def px(x, y):
        return ((x - X_RANGE[0]) * scale, (Y_RANGE[1] - y) * scale)

    img = Image.new("RGB", (width, height), COLORS["sky"])
    d = ImageDraw.Draw(img)
    d.rectangle([px(-12.5, T.FLOOR_TOP), px(12.5, Y_RANGE[0])], fill=COLORS["floor"])
    for side in (-1, 1):
        inner, outer = side * T.WALL_INNER, side * 13.73
        d.rectangle([px(min(inner, outer), Y_RANGE[1]), px(max(inner, outer), Y_RANGE[0])], fill=COLORS["wall"])
    d.rectangle([px(-T.NET_HALF_WIDTH, T.NET_TOP), px(T.NET_HALF_WIDTH, T.FLOOR_TOP)], fill=COLORS["net"])
    for agent in range(2):
        d.polygon([px(x, y) for x, y in corners[agent]], fill=COLORS["racket"][agent])
    bx, by = ball_pos
    d.ellipse([px(bx - T.BALL_RADIUS, by + T.BALL_RADIUS), px(bx + T.BALL_RADIUS, by - T.BALL_RADIUS)], fill=COLORS["ball"])
    return np.asarray(img)


def write_gif(frames: np.ndarray, path: str | Path, fps: int = 10) -> Path:
    """Writes frames (T, H, W, 3) as a looping GIF; 10 fps is real time (0.1 s per env step)."""
    frames = np.asarray(frames)
    if frames.ndim != 4 or frames.shape[-1] != 3 or len(frames) == 0:
        raise ValueError(f"frames must be a non-empty (T, H, W, 3) array, got shape {frames.shape}")
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    images = [Image.fromarray(f) for f in frames.astype(np.uint8)]
    images[0].save(path, save_all=True, append_images=images[1:], duration=int(1000 / fps), loop=0)
    return path
