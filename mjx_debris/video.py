"""Render evaluation episodes with MuJoCo's renderer (EGL or OSMesa), as MP4 or, without an encoder, a PNG strip."""

from __future__ import annotations

import os
import pathlib

import numpy as np


class NoRenderer(RuntimeError):
    """No OpenGL context could be created on this machine."""


def _renderer(mj_model, height: int, width: int):
    import mujoco

    errors = []
    for backend in [os.environ.get("MUJOCO_GL")] if os.environ.get("MUJOCO_GL") else ["egl", "osmesa"]:
        os.environ["MUJOCO_GL"] = backend
        try:
            return mujoco.Renderer(mj_model, height=height, width=width)
        except Exception as e:  # the GL libraries raise many types
            errors.append(f"{backend}: {e}")
    raise NoRenderer("no OpenGL context (" + "; ".join(errors) + "); on a CPU machine install OSMesa "
                     "(apt-get install libosmesa6) and set MUJOCO_GL=osmesa")


def frames(mj_model, qpos: np.ndarray, mocap_pos: np.ndarray, mocap_quat: np.ndarray, height=360, width=480):
    """RGB frames (T, H, W, 3) of the states (T, nq), the capture point and debris as mocap bodies."""
    import mujoco

    renderer = _renderer(mj_model, height, width)
    d = mujoco.MjData(mj_model)
    cam = mujoco.MjvCamera()
    cam.lookat[:] = [0.4, 0.0, 1.2]
    cam.distance, cam.azimuth, cam.elevation = 3.0, 140.0, -20.0
    out = []
    for q, mp, mq in zip(qpos, mocap_pos, mocap_quat):
        d.qpos[:], d.mocap_pos[:], d.mocap_quat[:] = q, mp, mq
        mujoco.mj_forward(mj_model, d)
        renderer.update_scene(d, camera=cam)
        out.append(renderer.render().copy())
    renderer.close()
    return np.stack(out)


def write(path: pathlib.Path, images: np.ndarray, fps: float) -> pathlib.Path:
    """MP4 through imageio's ffmpeg plugin; else a PNG strip of every 10th frame next to `path`."""
    import imageio.v2 as imageio

    path.parent.mkdir(parents=True, exist_ok=True)
    try:
        imageio.mimwrite(path, list(images), fps=fps)
        return path
    except Exception:  # no video encoder available
        strip = path.with_suffix(".png")
        imageio.imwrite(strip, np.concatenate(list(images[::10]), axis=1))
        return strip
