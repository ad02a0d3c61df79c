"""Render evaluation episodes with MuJoCo's renderer, to MP4 or, without a video encoder, to a PNG strip.

MuJoCo loads the OpenGL backend that MUJOCO_GL names once, when `mujoco` is first imported, so a command line
that renders calls `import_mujoco()` before anything else imports mujoco. Headless backends: `egl` (GPU drivers,
or Mesa's CPU renderer: Debian's libegl1, libegl-mesa0 and libgl1-mesa-dri) and `osmesa` (Debian's libosmesa6);
`glfw` needs a screen. The MP4 encoder is imageio's ffmpeg plugin, with the ffmpeg binary of imageio-ffmpeg.
"""

from __future__ import annotations

import os
import pathlib
import shutil
import warnings

import numpy as np

HINT = ("without a screen, set MUJOCO_GL=egl (apt-get install libegl1 libegl-mesa0 libgl1-mesa-dri) or "
        "MUJOCO_GL=osmesa (apt-get install libosmesa6) before mujoco is imported")
STRIP_FRAMES = 8  # frames in the PNG strip written where no video encoder is available
CAMERA_DISTANCE, CAMERA_AZIMUTH, CAMERA_ELEVATION = 2.4, 135.0, -20.0  # m, deg, deg: the arm, point and box in view


class NoRenderer(RuntimeError):
    """No OpenGL context for MuJoCo's renderer can be created on this machine; the message is one line."""


def _one_line(e) -> str:
    lines = str(e).strip().splitlines()
    return f"{type(e).__name__}: {lines[0]}" if lines else type(e).__name__


def import_mujoco():
    """Import mujoco with MUJOCO_GL set to egl where unset; NoRenderer where the import fails, as it does for an
    unknown MUJOCO_GL or for MUJOCO_GL=osmesa without libOSMesa. No effect on the backend once mujoco is imported."""
    backend = os.environ.setdefault("MUJOCO_GL", "egl")
    try:
        import mujoco
    except Exception as e:  # raised by mujoco's import of its OpenGL backend (RuntimeError, AttributeError...)
        raise NoRenderer(f"mujoco cannot be imported with MUJOCO_GL={backend!r} ({_one_line(e)}); {HINT}") from None
    return mujoco


def renderer(mj_model, height: int, width: int):
    """A mujoco.Renderer of height x width pixels, or NoRenderer saying why not and what to install."""
    buffer = mj_model.vis.global_
    if width > buffer.offwidth or height > buffer.offheight:
        raise ValueError(f"frame {width}x{height} exceeds the model's offscreen buffer "
                         f"{buffer.offwidth}x{buffer.offheight}")
    mujoco = import_mujoco()
    with warnings.catch_warnings(record=True) as caught:  # glfw reports a missing screen as warnings first
        warnings.simplefilter("always")
        try:
            return mujoco.Renderer(mj_model, height=height, width=width)
        except Exception as e:  # the GL libraries fail with many types (ImportError, RuntimeError, FatalError...)
            causes = "; ".join(dict.fromkeys([_one_line(w.message) for w in caught] + [_one_line(e)]))
            raise NoRenderer(f"no OpenGL renderer with MUJOCO_GL={os.environ.get('MUJOCO_GL', '')!r} ({causes}); "
                             f"{HINT}") from None


def check_renderer() -> None:
    """Create and close a small renderer on an empty model; NoRenderer where that is impossible."""
    renderer(import_mujoco().MjModel.from_xml_string("<mujoco/>"), 16, 16).close()


def has_encoder() -> bool:
    """Whether imageio can write MP4 here: its ffmpeg plugin needs imageio-ffmpeg and the ffmpeg it names (its own
    binary, or IMAGEIO_FFMPEG_EXE)."""
    try:
        import imageio_ffmpeg

        return shutil.which(imageio_ffmpeg.get_ffmpeg_exe()) is not None
    except (ImportError, RuntimeError):
        return False


def camera(robot, qpos: np.ndarray, mocap_pos: np.ndarray):
    """A world-fixed camera looking at the midpoint of the shoulder (joint 2) and the capture point of one state."""
    import mujoco

    d = mujoco.MjData(robot.mj)
    d.qpos[:] = qpos
    mujoco.mj_kinematics(robot.mj, d)
    cam = mujoco.MjvCamera()
    cam.lookat[:] = (d.xpos[robot.idx.link_bodies[1]] + mocap_pos[robot.idx.capture_mocap]) / 2
    cam.distance, cam.azimuth, cam.elevation = CAMERA_DISTANCE, CAMERA_AZIMUTH, CAMERA_ELEVATION
    return cam


def frames(robot, qpos: np.ndarray, mocap_pos: np.ndarray, mocap_quat: np.ndarray, height: int = 480,
           width: int = 640):
    """Yield the RGB frame (height, width, 3) of each state: qpos (T, nq), mocap poses (T, nmocap, 3 | 4).

    The capture point and the debris box are mocap bodies, so they are drawn where the states put them; the
    camera is fixed at the first state (`camera`).
    """
    import mujoco

    cam = camera(robot, qpos[0], mocap_pos[0])
    d = mujoco.MjData(robot.mj)
    with renderer(robot.mj, height, width) as r:
        for q, mp, mq in zip(qpos, mocap_pos, mocap_quat):
            d.qpos[:], d.mocap_pos[:], d.mocap_quat[:] = q, mp, mq
            mujoco.mj_forward(robot.mj, d)
            r.update_scene(d, camera=cam)
            yield r.render()


def strip_indices(n: int, count: int = STRIP_FRAMES) -> np.ndarray:
    """`count` evenly spaced frame indices of n frames, first and last included (all n if n <= count)."""
    return np.unique(np.linspace(0, n - 1, min(n, count)).round().astype(int))


def write_strip(path: pathlib.Path, images) -> pathlib.Path:
    """The images side by side in one PNG."""
    import imageio.v2 as imageio

    path.parent.mkdir(parents=True, exist_ok=True)
    imageio.imwrite(path, np.concatenate(list(images), axis=1), format="PNG")
    return path


def render(path: pathlib.Path, robot, qpos: np.ndarray, mocap_pos: np.ndarray, mocap_quat: np.ndarray,
           fps: float) -> pathlib.Path:
    """Render the states to the MP4 `path`; without a video encoder, STRIP_FRAMES of them to a PNG strip next to
    it (`path` with suffix .png). Returns the path written."""
    if not has_encoder():
        pick = strip_indices(len(qpos))
        return write_strip(path.with_suffix(".png"), frames(robot, qpos[pick], mocap_pos[pick], mocap_quat[pick]))
    import imageio.v2 as imageio

    path.parent.mkdir(parents=True, exist_ok=True)
    with warnings.catch_warnings(), imageio.get_writer(path, format="FFMPEG", fps=fps) as writer:
        # JAX warns at every fork; imageio's ffmpeg subprocess execs at once, so the warning does not apply
        warnings.filterwarnings("ignore", "os.fork", RuntimeWarning)
        for image in frames(robot, qpos, mocap_pos, mocap_quat):
            writer.append_data(image)
    return path
