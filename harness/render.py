"""Offscreen rendering of greedy rollouts to a GIF or MP4, on a machine without a display.

PyBullet (`*BulletEnv-v0`): the env's own `rgb_array` rendering. Its physics client is `DIRECT` (no GUI, no
OpenGL context), where PyBullet draws with its CPU renderer, TinyRenderer; nothing to install. The env's debug-camera
move before each frame is dropped (`without_debug_camera`: pybullet asks client 0 for it, whichever client renders).
MuJoCo (`-v5`): MuJoCo's offscreen renderer through an OpenGL platform chosen by `MUJOCO_GL`: `egl` (Debian:
libegl1 libegl-mesa0 libgl1-mesa-dri, Mesa's software rasteriser where there is no GPU) or `osmesa` (libosmesa6).
When the user has not set it, `MUJOCO_GL` is set here, before the first MuJoCo context is made, to the first
of egl, osmesa whose library is found.
Any other env: its `rgb_array` frames, resized.

GIF: Pillow, one palette for the whole video (so that unchanged pixels cost nothing), no dithering.
MP4: imageio with imageio-ffmpeg (H.264, yuv420p), `pip install -e '.[video]'`.
Every check (suffix, writer, folder, a first frame) runs in `check_output` / `RenderSpec.open` before any
episode, and the file is written at the end, atomically.
"""

from __future__ import annotations

import ctypes.util
import dataclasses
import math
import os
from pathlib import Path

import numpy as np

from algorithms.config import ConfigError

from .episodes import play

VIDEO_EXTRA = "pip install -e '.[video]' (imageio, imageio-ffmpeg, Pillow)"
MUJOCO_HELP = ("install Debian's libegl1 libegl-mesa0 libgl1-mesa-dri and set MUJOCO_GL=egl, "
               "or libosmesa6 and MUJOCO_GL=osmesa")


def one_line(e: BaseException, limit: int = 160) -> str:
    text = str(e).strip()
    return f"{type(e).__name__}: {text.splitlines()[0][:limit]}" if text else type(e).__name__


# --- output files ---------------------------------------------------------------------------------
def check_output(path: Path) -> str:
    """'gif' or 'mp4' when `path` can be written with what is installed; ConfigError (one line) otherwise."""
    path = Path(path)
    suffix = path.suffix.lower()
    if suffix == ".gif":
        try:
            import PIL.Image  # noqa: F401
        except ImportError:
            raise ConfigError(f"--video {path}: writing a GIF needs Pillow; {VIDEO_EXTRA}") from None
        kind = "gif"
    elif suffix == ".mp4":
        try:
            import imageio  # noqa: F401
            import imageio_ffmpeg

            imageio_ffmpeg.get_ffmpeg_exe()
        except Exception as e:  # ImportError, or no ffmpeg binary for this platform
            raise ConfigError(f"--video {path}: writing MP4 needs imageio and imageio-ffmpeg ({one_line(e, 80)}); {VIDEO_EXTRA}; "
                              f"or write a .gif, which needs only Pillow") from None
        kind = "mp4"
    else:
        raise ConfigError(f"--video {path}: cannot write {suffix or 'a name without a suffix'}; use FILE.gif (Pillow) or FILE.mp4 (imageio + imageio-ffmpeg)")
    if path.is_dir():
        raise ConfigError(f"--video {path}: is a folder; name a file, e.g. {path / ('episode.' + kind)}")
    folder = path.parent
    while not folder.exists() and folder != folder.parent:
        folder = folder.parent
    if not folder.is_dir() or not os.access(folder, os.W_OK | os.X_OK):
        raise ConfigError(f"--video {path}: cannot write in {folder}")
    return kind


def write_video(path: Path, kind: str, frames: list[np.ndarray], fps: float) -> None:
    """Write `frames` ([H, W, 3] uint8, all one size) at `fps`, atomically (a temporary file renamed over `path`)."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.stem}.{os.getpid()}.tmp{path.suffix}")
    try:
        (_write_gif if kind == "gif" else _write_mp4)(tmp, frames, fps)
        os.replace(tmp, path)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise


def gif_frame_ms(fps: float) -> int:
    """GIF delays are whole centiseconds, and viewers play delays under 20 ms slowly: at least 20 ms."""
    return max(20, int(round(100.0 / fps)) * 10)


def _write_gif(path: Path, frames: list[np.ndarray], fps: float) -> None:
    from PIL import Image

    sample = [frames[i] for i in sorted(set(np.linspace(0, len(frames) - 1, min(8, len(frames))).astype(int)))]
    palette = Image.fromarray(np.concatenate(sample, axis=0)).quantize(colors=128, method=Image.Quantize.MEDIANCUT)
    images = [Image.fromarray(f).quantize(palette=palette, dither=Image.Dither.NONE) for f in frames]
    images[0].save(path, format="GIF", save_all=True, append_images=images[1:], duration=gif_frame_ms(fps), loop=0)


def _write_mp4(path: Path, frames: list[np.ndarray], fps: float) -> None:
    import imageio.v2 as imageio

    with imageio.get_writer(path, format="FFMPEG", mode="I", fps=fps, codec="libx264", pixelformat="yuv420p",
                            quality=7, macro_block_size=2, ffmpeg_log_level="error") as writer:
        for f in frames:
            writer.append_data(f)


# --- render environments --------------------------------------------------------------------------
def backend_of(env_id: str) -> str:
    """'bullet', 'mujoco' or 'other', from the registered entry point."""
    import gymnasium as gym

    from .envs import check_env_id

    check_env_id(env_id)
    entry = gym.spec(env_id.rpartition(":")[2]).entry_point
    entry = entry if isinstance(entry, str) else f"{getattr(entry, '__module__', '')}.{getattr(entry, '__qualname__', '')}"
    if "pybullet_envs_gymnasium" in entry:
        return "bullet"
    if "gymnasium.envs.mujoco" in entry or "mujoco" in entry.lower():
        return "mujoco"
    return "other"


def choose_mujoco_gl() -> str:
    """`MUJOCO_GL` as the user set it, else the first offscreen platform whose library is here (and set it)."""
    gl = os.environ.get("MUJOCO_GL")
    if gl:
        if gl not in ("egl", "osmesa", "glfw"):
            raise ConfigError(f"MUJOCO_GL={gl!r}: MuJoCo's offscreen rendering takes egl or osmesa (glfw needs a display); {MUJOCO_HELP}")
        return gl
    platform = os.environ.get("PYOPENGL_PLATFORM", "").lower()
    candidates = [platform] if platform in ("egl", "osmesa") else ["egl", "osmesa"]
    libraries = {"egl": "EGL", "osmesa": "OSMesa"}
    for gl in candidates:
        if ctypes.util.find_library(libraries[gl]):
            os.environ["MUJOCO_GL"] = gl  # read when the first rendering context is made, not at import
            return gl
    raise ConfigError(f"MuJoCo offscreen rendering: no EGL or OSMesa library found (MUJOCO_GL is not set); {MUJOCO_HELP}")


@dataclasses.dataclass
class RenderSpec:
    """How to render `env_id` at `width` x `height`; `open()` makes an env that renders (checked on a first frame)."""

    env_id: str
    width: int
    height: int
    fast: bool = False  # MuJoCo: no shadows or reflections (about 7x faster on Mesa's CPU rasteriser)
    backend: str = ""
    gl: str = ""

    def __post_init__(self):
        self.backend = backend_of(self.env_id)
        if self.backend == "mujoco":
            self.gl = choose_mujoco_gl()

    def describe(self) -> str:
        lite = ", no shadows or reflections" if self.fast else ""
        return {"bullet": "PyBullet TinyRenderer (CPU, DIRECT client)", "mujoco": f"MuJoCo offscreen, MUJOCO_GL={self.gl}{lite}",
                "other": "the env's rgb_array frames"}[self.backend]

    def open(self):
        """A fresh env in `rgb_array` mode, made and first reset as `make_env` does (so its episodes are the
        evaluation's); one frame is rendered here, so a rendering failure is one line before any episode."""
        import gymnasium as gym

        from .envs import quiet_stdout

        env_id = self.env_id.rpartition(":")[2]
        kwargs = {"width": self.width, "height": self.height} if self.backend == "mujoco" else {}
        env = None
        try:
            with quiet_stdout():
                env = gym.make(env_id, render_mode="rgb_array", **kwargs)
                if self.backend == "bullet":
                    env.unwrapped._render_width, env.unwrapped._render_height = self.width, self.height
                    without_debug_camera(env)
                env.reset(seed=0)
                frame = env.render()
                if self.fast and self.backend == "mujoco":
                    _no_shadows(env)
        except Exception as e:
            if env is not None:
                close_env(env)
            raise ConfigError(self._failure(e)) from None
        if not isinstance(frame, np.ndarray) or frame.ndim != 3 or frame.shape[2] < 3:
            close_env(env)
            raise ConfigError(f"--video: {self.env_id} renders no RGB frame in rgb_array mode (got {type(frame).__name__}); it cannot be recorded")
        return env

    def _failure(self, e: Exception) -> str:
        if self.backend == "mujoco":
            return f"--video: MuJoCo offscreen rendering failed with MUJOCO_GL={self.gl} ({one_line(e, 100)}); {MUJOCO_HELP}"
        if self.backend == "bullet":
            return f"--video: PyBullet rendering failed ({one_line(e, 100)})"
        hint = "; pip install pygame (Gymnasium's classic-control envs draw with it)" if "pygame" in str(e) and "pip install" not in str(e) else ""
        return f"--video: {self.env_id} cannot render rgb_array frames ({one_line(e, 100)}){hint}"

    def frame(self, env) -> np.ndarray:
        with _quiet():
            frame = np.asarray(env.render())[..., :3]
        if frame.shape[:2] != (self.height, self.width):
            from PIL import Image

            frame = np.asarray(Image.fromarray(np.ascontiguousarray(frame, dtype=np.uint8)).resize((self.width, self.height), Image.BILINEAR))
        return np.ascontiguousarray(frame, dtype=np.uint8)


class _NoDebugCamera:
    """Stands in for pybullet_envs_gymnasium's `Camera` in an `rgb_array` env: `move_and_look_at` does nothing."""

    def __init__(self, env):
        self.env = env

    def move_and_look_at(self, i, j, k, x, y, z) -> None:
        pass


def without_debug_camera(env) -> None:
    """Let a PyBullet env render `rgb_array` frames whichever physics clients this process has connected.

    pybullet_envs_gymnasium's `render()` calls the env's `camera_adjust` first, which moves the GUI's debug camera
    (`Camera.move_and_look_at`: `getDebugVisualizerCamera`, then `resetDebugVisualizerCamera`). pybullet 3.2.7's
    `getDebugVisualizerCamera` ignores `physicsClientId` and asks client 0, so an env rendered only while client 0 was
    connected: with another env holding client 0, closing that env made the next frame fail ("Not connected to physics
    server"). An `rgb_array` frame does not use the debug camera (its view is `_cam_dist`, `_cam_yaw`, `_cam_pitch`
    about the robot), so the move is dropped: the same frames, byte for byte (tests/test_evaluate.py), and no call to
    client 0."""
    base = env.unwrapped
    if hasattr(base, "camera") and hasattr(base.camera, "move_and_look_at"):
        base.camera = _NoDebugCamera(base)


def _no_shadows(env) -> None:
    """Turn off the shadow and reflection passes of the env's MuJoCo scene (they persist across renders)."""
    import mujoco

    viewer = env.unwrapped.mujoco_renderer.viewer
    viewer.scn.flags[mujoco.mjtRndFlag.mjRND_SHADOW] = 0
    viewer.scn.flags[mujoco.mjtRndFlag.mjRND_REFLECTION] = 0


def _quiet():
    from .envs import quiet_stdout

    return quiet_stdout()


def close_env(env) -> None:
    """`env.close()`, freeing MuJoCo's render contexts (`MjrContext`) first, each in its own GL context.

    Gymnasium's close destroys the GL context but leaves the MjrContext to the garbage collector, whose
    `mjr_freeContext` then deletes its framebuffers and textures in whatever context is current by then: another
    env's, which then renders black frames (seen with EGL here when one env per tile is opened in turn)."""
    renderer = getattr(env.unwrapped, "mujoco_renderer", None)
    for viewer in list(getattr(renderer, "_viewers", {}).values()):
        try:
            viewer.make_context_current()
            viewer.con.free()
        except Exception:
            pass
    try:
        env.close()
    except Exception:
        pass


def env_fps(env) -> float:
    """Simulated steps per second: the env's `dt`, else its metadata's render_fps, else 30."""
    dt = getattr(env.unwrapped, "dt", None)
    if isinstance(dt, (int, float)) and dt > 0:
        return 1.0 / float(dt)
    fps = (env.metadata or {}).get("render_fps")
    return float(fps) if fps else 30.0


# --- recordings -----------------------------------------------------------------------------------
@dataclasses.dataclass
class Recording:
    """One rendered episode: frames after the reset and after every `every`-th step (and the last step)."""

    label: str
    frames: list[np.ndarray]
    steps: list[int]  # the step count at each frame
    returns: list[float]  # the return so far at each frame
    episode_return: float = 0.0
    length: int = 0


def record(spec: RenderSpec, env, policy, label: str, seed: int, every: int, max_steps: int | None) -> Recording:
    """Roll `policy` greedily on `env` (fresh, from `spec.open()`) from `reset(seed=seed)`, as an evaluation episode is
    played (`harness.episodes.play`), rendering the reset and every `every`-th step (and the last); closes `env`."""
    rec = Recording(label, [], [], [])

    def draw(t: int, total: float, done: bool) -> None:
        if t % every == 0 or done:
            rec.frames.append(spec.frame(env))
            rec.steps.append(t)
            rec.returns.append(total)

    try:
        with _quiet():
            episode = play(env, policy, seed, max_steps, on_step=draw)
        rec.episode_return, rec.length = episode.ret, episode.steps
        return rec
    finally:
        close_env(env)


def expected_frames(length: int, every: int) -> int:
    """Frames of a recording of a `length`-step episode: the reset, every `every`-th step, and the last step."""
    return 1 + length // every + (1 if length % every else 0)


def _font(size: int):
    from PIL import ImageFont

    try:
        return ImageFont.load_default(size=size)
    except TypeError:  # Pillow < 10.1: the bitmap font only
        return ImageFont.load_default()


def labelled(frame: np.ndarray, lines: list[str], font) -> np.ndarray:
    """`frame` with `lines` on a black box in its top-left corner."""
    from PIL import Image, ImageDraw

    image = Image.fromarray(frame)
    draw = ImageDraw.Draw(image)
    text = "\n".join(lines)
    left, top, right, bottom = draw.multiline_textbbox((3, 2), text, font=font, spacing=1)
    draw.rectangle((0, 0, right + 3, bottom + 3), fill=(0, 0, 0))
    draw.multiline_text((3, 2), text, fill=(255, 255, 255), font=font, spacing=1)
    return np.asarray(image)


GAP = 2  # black pixels between tiles (even, so that an MP4's sides stay even)


def grid_shape(n: int) -> tuple[int, int]:
    """(rows, columns) of `n` tiles: as square as possible, wider than tall."""
    cols = math.ceil(math.sqrt(n))
    return math.ceil(n / cols), cols


def compose(recordings: list[Recording], width: int, height: int) -> list[np.ndarray]:
    """The video's frames: one recording labelled, or several side by side in a grid (each holds its last
    frame once its episode has ended), every tile labelled with its policy, step and return so far."""
    font = _font(11 if width >= 240 else 9)
    n_frames = max(len(r.frames) for r in recordings)
    rows, cols = grid_shape(len(recordings))
    gap = GAP if len(recordings) > 1 else 0
    out = []
    for k in range(n_frames):
        canvas = np.zeros((rows * height + (rows - 1) * gap, cols * width + (cols - 1) * gap, 3), np.uint8)
        for i, rec in enumerate(recordings):
            j = min(k, len(rec.frames) - 1)
            ended = " (ended)" if k >= len(rec.frames) - 1 and len(recordings) > 1 and k > 0 else ""
            tile = labelled(rec.frames[j], [rec.label, f"t={rec.steps[j]} R={rec.returns[j]:.1f}{ended}"], font)
            r, c = divmod(i, cols)
            y, x = r * (height + gap), c * (width + gap)
            canvas[y:y + height, x:x + width] = tile
        out.append(canvas)
    return out
