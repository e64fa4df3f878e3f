"""Headless rendering of Tennis rollouts (Pillow): RGB frames and GIFs.

Rendering runs on the host, after the rollout: pass the stacked physics of one env (leading
time axis, ``TennisPhysics`` or ``CompetitivePhysics``), e.g. the ``pipeline_state``
collected by a ``lax.scan``.
"""
from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Callable

import jax
import numpy as np
from PIL import Image, ImageDraw

from envs import tennis as T
from envs import tennis_competitive as C


@dataclass(frozen=True)
class Court:
    """What is drawn of one Tennis build: the view, the floor's top, the net's top and half
    width, the walls' inner faces, the ball's radius, and the rackets' corners (states ->
    (2, 4, 2) world corners)."""

    x_range: tuple[float, float]
    y_range: tuple[float, float]
    floor_top: float
    net_top: float
    net_half_width: float
    wall_inner: float
    ball_radius: float
    corners: Callable


COURTS = {
    T.TennisPhysics: Court((-13.73, 13.73), (-3.75, 9.0), T.FLOOR_TOP, T.NET_TOP, T.NET_HALF_WIDTH, T.WALL_INNER, T.BALL_RADIUS,
                           lambda ps: T.racket_corners(ps.racket_pos)),
    C.CompetitivePhysics: Court((-12.38, 12.38), (-7.4, 6.5), C.FLOOR_TOP, C.NET_TOP, C.NET_HALF_WIDTH, C.WALL_INNER,
                                C.BALL_RADIUS, C.racket_corners),
}
"""The court of each physics state type: ``envs.tennis`` (v0.4) and ``envs.tennis_competitive``."""
COLORS = {
    "sky": (235, 242, 250),
    "floor": (96, 160, 96),
    "net": (60, 60, 60),
    "wall": (150, 150, 160),
    "racket": ((40, 90, 200), (200, 60, 50)),
    "ball": (235, 200, 30),
}


def render_frames(physics, width: int = 480) -> np.ndarray:
    """RGB frames (T, H, W, 3) uint8 of one env's trajectory (T stacked states of a Tennis
    build: ``TennisPhysics`` or ``CompetitivePhysics``)."""
    if type(physics) not in COURTS:
        raise TypeError(f"render_frames draws Tennis physics ({', '.join(k.__name__ for k in COURTS)}), got {type(physics).__name__}")
    court = COURTS[type(physics)]
    ps = jax.tree.map(np.asarray, physics)
    if ps.ball_pos.ndim != 2 or ps.racket_pos.shape[1:] != (2, 2):
        raise ValueError(
            "render_frames expects one env's states stacked over time: ball_pos (T, 2), "
            f"racket_pos (T, 2, 2); got {ps.ball_pos.shape} and {ps.racket_pos.shape}"
        )
    corners = np.asarray(jax.vmap(court.corners)(physics))
    return np.stack([_draw(court, ps.ball_pos[t], corners[t], width) for t in range(ps.ball_pos.shape[0])])


def _draw(court: Court, ball_pos: np.ndarray, corners: np.ndarray, width: int) -> np.ndarray:
    (x0, x1), (y0, y1) = court.x_range, court.y_range
    scale = width / (x1 - x0)
    height = int(round((y1 - y0) * scale))

    def px(x, y):
        return ((x - x0) * scale, (y1 - y) * scale)

    img = Image.new("RGB", (width, height), COLORS["sky"])
    d = ImageDraw.Draw(img)
    d.rectangle([px(x0, court.floor_top), px(x1, y0)], fill=COLORS["floor"])
    for side in (-1, 1):
        inner, outer = side * court.wall_inner, side * x1
        d.rectangle([px(min(inner, outer), y1), px(max(inner, outer), y0)], fill=COLORS["wall"])
    d.rectangle([px(-court.net_half_width, court.net_top), px(court.net_half_width, court.floor_top)], fill=COLORS["net"])
    for agent in range(2):
        d.polygon([px(x, y) for x, y in corners[agent]], fill=COLORS["racket"][agent])
    bx, by = ball_pos
    r = court.ball_radius
    d.ellipse([px(bx - r, by + r), px(bx + r, by - r)], fill=COLORS["ball"])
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
