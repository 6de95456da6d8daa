"""Videos of a trained policy: `ermrl evaluate RUN --video out.mp4|out.gif`.

The run's numpy policy acts deterministically in an env made with render_mode='rgb_array'.
MuJoCo renders headless through EGL (MUJOCO_GL=egl, set here unless the user chose a backend);
imageio and its ffmpeg wheel (the 'video' extra) write the file, imported only when asked for.
"""

from __future__ import annotations

import os
import sys
import tempfile
from pathlib import Path

import numpy as np

from ermrl.core.errors import ConfigError, EnvError
from ermrl.core.folder import Folder

FORMATS = (".mp4", ".gif")


def check_target(path: Path) -> None:
    """Refuse a format or folder we cannot write, before any rendering."""
    if path.suffix.lower() not in FORMATS:
        raise ConfigError(f"--video '{path}': give a file ending in .mp4 or .gif")
    if not path.parent.is_dir():
        raise ConfigError(f"--video '{path}': folder '{path.parent}' does not exist")
    try:
        import imageio.v3  # noqa: F401

        if path.suffix.lower() == ".mp4":
            import imageio_ffmpeg  # noqa: F401
    except ImportError:
        raise ConfigError("videos need the video extra: pip install 'ermrl[video]'") from None


def frames(env_id: str, policy, episodes: int, seconds: float, seed: int,
           max_episode_steps: int | None = None, size: int = 480) -> tuple[list[np.ndarray], float]:
    """Up to `seconds` of frames (at the env's own frame rate) over at most `episodes` episodes."""
    if "mujoco" not in sys.modules:
        os.environ.setdefault("MUJOCO_GL", "egl")
    from ermrl.training.envs import make_env

    env = make_env(env_id, max_episode_steps, rescale=False, render_mode="rgb_array", size=size)
    fps = float(env.metadata.get("render_fps") or 30)
    limit = max(1, round(seconds * fps))
    out: list[np.ndarray] = []
    try:
        obs, _ = env.reset(seed=seed)
        for _ in range(episodes):
            out.append(_render(env, env_id))
            while len(out) < limit:
                obs, _, terminated, truncated, _ = env.step(np.asarray(policy(obs), np.float32))
                out.append(_render(env, env_id))
                if terminated or truncated:
                    break
            if len(out) >= limit:
                break
            obs, _ = env.reset()
    finally:
        env.close()
    return out[:limit], fps


def _render(env, env_id: str) -> np.ndarray:
    try:
        frame = env.render()
    except Exception as e:  # the renderers raise many types (GLError, FatalError, ImportError...)
        raise EnvError(f"cannot render '{env_id}': {type(e).__name__}: {e}; MuJoCo renders "
                       "headless with MUJOCO_GL=egl (libEGL) or MUJOCO_GL=osmesa") from None
    if not isinstance(frame, np.ndarray) or frame.ndim != 3:
        raise EnvError(f"'{env_id}' renders no RGB frames (render_mode='rgb_array' gave "
                       f"{type(frame).__name__})")
    return frame


def write(out: Folder, name: str, images: list[np.ndarray], fps: float) -> None:
    """Encoded in a private temporary folder (imageio's writers need a path), then written into
    `out` whole through the folder module."""
    import imageio.v3 as iio

    suffix = Path(name).suffix.lower()
    with tempfile.TemporaryDirectory(prefix="ermrl-video-") as tmp:
        path = Path(tmp) / f"clip{suffix}"
        if suffix == ".gif":
            iio.imwrite(path, np.stack(images), extension=".gif", duration=1000 / fps, loop=0)
        else:
            iio.imwrite(path, np.stack(images), plugin="FFMPEG", fps=fps, codec="libx264",
                        macro_block_size=1)
        out.write(name, path.read_bytes())


def filmstrip(out: Folder, name: str, images: list[np.ndarray], n: int = 8) -> None:
    """n frames side by side as one PNG: the stand-in where no ffmpeg is installed."""
    import io

    import matplotlib.image as mpimg

    pick = [images[round(i)] for i in np.linspace(0, len(images) - 1, min(n, len(images)))]
    buf = io.BytesIO()
    mpimg.imsave(buf, np.concatenate(pick, axis=1), format="png")
    out.write(name, buf.getvalue())
