"""Single interactive trials on CPU MuJoCo (C) and rendering to an animated GIF.

Offscreen rendering needs an OpenGL backend: set ``MUJOCO_GL=egl`` (headless, Mesa/NVIDIA) or
``osmesa`` before importing mujoco. GIFs are written with Pillow (a matplotlib dependency).

>>> # MUJOCO_GL=egl python -c "import jaxtele.sim.render as r; r.render_scripted_plank('perfect', 'p.gif')"
"""

from __future__ import annotations

from pathlib import Path

import mujoco
import numpy as np


def save_gif(frames, path, fps: float = 15.0) -> Path:
    """Write RGB frames (list of (H, W, 3) uint8) to an animated GIF; returns the path."""
    from PIL import Image

    from jaxtele.errors import RangeError

    if len(frames) == 0:
        raise RangeError("no frames to write")
    imgs = [Image.fromarray(np.asarray(f, dtype=np.uint8)) for f in frames]
    path = Path(path)
    imgs[0].save(path, save_all=True, append_images=imgs[1:], duration=int(1000 / fps), loop=0)
    return path


def _camera(lookat, distance, azimuth, elevation):
    cam = mujoco.MjvCamera()
    cam.lookat[:] = lookat
    cam.distance, cam.azimuth, cam.elevation = distance, azimuth, elevation
    return cam


def render_plank_commands(q0, cmds, path, every: int = 2, size=(240, 320), fps: float = 15.0):
    """Run one plank trial from commands in C MuJoCo and save a GIF (every ``every``-th tick).

    Returns ``(PlankOutcome, path)``.
    """
    from jaxtele.sim import plank as P

    scene = P.plank_scene()
    r = mujoco.Renderer(scene.m, *size)
    cam = _camera((0.1, 0.0, -0.15), 1.1, 200.0, -25.0)
    frames: list = []
    try:
        _, out = P.rollout_commands_c(q0, cmds, renderer=r, frames=frames, camera=cam,
                                      render_every=every)
    finally:
        r.close()
    return out, save_gif(frames, path, fps)


def render_scripted_plank(kind: str, path, duration: float = 9.0, **kw):
    """GIF of a scripted plank trial (``kind`` as in :func:`jaxtele.sim.plank.scripted_commands`)."""
    from jaxtele.sim import plank as P

    q0, cmds = P.scripted_commands(kind, duration)
    return render_plank_commands(q0, cmds, path, **kw)
