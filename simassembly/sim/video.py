"""Offline trial videos: offscreen MuJoCo renders of a scene camera (+ a wrist view) written to mp4.

A :class:`TrialVideo` is an ``on_tick`` callback for :func:`simassembly.eval.trial.run_trial`:
it renders whenever the simulated time since the first control tick reaches the
next frame time ``i / fps`` (so with 10 ms ticks and 20 fps every 5th tick is
drawn) and streams frames to ffmpeg. The last ~1 s of frames is held back so
that :meth:`TrialVideo.finish` can write the outcome and failure reason on it.

Rendering only reads ``MjData``: the physics is the same with and without a video. A
video that fails mid-trial (renderer, encoder or disk fault) stops recording and
keeps the error; the trial goes on untouched and :meth:`TrialVideo.finish` raises
an :class:`~simassembly.errors.InfrastructureError` naming the file, so a broken
video is reported, never recorded as the trial's outcome. :func:`check_renderer`
(from :mod:`.renderer`) is the preflight a front end runs before the first trial.
The wrist view is a camera placed every frame at the gripper's ``tcp`` site
(set on the rendered scene, not added to the model), offset to the side of the
fingers and looking along the approach axis. ``MUJOCO_GL`` defaults to ``egl`` without a display.
"""

from __future__ import annotations

import os
import re
from collections import deque
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..errors import ConfigError, InfrastructureError, UnknownNameError
from ..outputs import check_output_dir, create_fresh, path_component
from .renderer import BACKENDS, check_renderer  # noqa: F401  (the preflight lives with the renderer)

MIN_SIZE, MAX_SIZE = 32, 4096  # [px] per side
MAX_FPS = 240.0
ANNOTATE_S = 1.0  # [s] the outcome is written on the last this-many seconds of frames
# wrist camera in the tcp frame (+z approach, +y closing line): beside the jaws, behind the pads [m]
WRIST_EYE_TCP = np.array([-0.10, 0.0, -0.10])
WRIST_TARGET_TCP = np.array([0.0, 0.0, 0.10])


@dataclass(frozen=True)
class VideoSpec:
    """Where and how to record: one ``<dir>/<task>_<policy>_seed<S>.mp4`` per trial."""

    directory: str
    camera: str = "cam_left"
    width: int = 320  # [px] of each view
    height: int = 240
    fps: float = 20.0
    wrist: bool = True  # the wrist view beside the scene camera's
    msaa: int = 0  # offscreen multisamples: 0 renders ~2x faster than MuJoCo's default 4 on Mesa

    def path_for(self, task: str, policy: str, seed: int) -> Path:
        """The trial's file, always directly in :attr:`directory`: the task and policy names are made safe file-name
        parts (a ``remote://host:port`` spec or a pair folder's ``../x`` never becomes a subfolder)."""
        return Path(self.directory) / f"{path_component(task)}_{path_component(policy)}_seed{int(seed)}.mp4"


def ensure_gl_backend() -> None:
    """EGL unless the user chose a backend or has a display: the rule of ``simassembly/__init__.py``,
    repeated so that spawned workers inherit it through the environment."""
    if "MUJOCO_GL" not in os.environ and not os.environ.get("DISPLAY"):
        os.environ["MUJOCO_GL"] = "egl"


def parse_video_size(text: str, flag: str = "--video-size") -> tuple[int, int]:
    """``"WxH"`` -> (width, height) [px]; even numbers in MIN_SIZE..MAX_SIZE (H.264 wants even sides). ``flag``
    names the option in the error (an image size elsewhere uses the same rule)."""
    m = re.fullmatch(r"\s*(\d+)\s*[xX]\s*(\d+)\s*", text)
    if not m:
        raise ConfigError(f"{flag} {text!r}: expected WIDTHxHEIGHT in pixels, e.g. 320x240")
    w, h = int(m.group(1)), int(m.group(2))
    for side, v in (("width", w), ("height", h)):
        if not MIN_SIZE <= v <= MAX_SIZE or v % 2:
            raise ConfigError(f"{flag} {text!r}: {side} {v} must be an even number in {MIN_SIZE}..{MAX_SIZE}")
    return w, h


def validate_fps(fps: float) -> None:
    if not (0.0 < fps <= MAX_FPS):
        raise ConfigError(f"--video-fps {fps}: must be in (0, {MAX_FPS:g}]")


def validate_camera(camera: str, valid: tuple[str, ...]) -> None:
    if camera not in valid:
        raise UnknownNameError("camera", camera, valid)


def check_video_dir(directory: str | os.PathLike, flag: str = "--video") -> Path:
    """The ``--video`` folder, checked before any trial (``simassembly.outputs.check_output_dir``): absent and
    creatable, or a writable folder; a file, FIFO or device is refused with a ConfigError. A folder that already
    holds videos is accepted (each trial's file is named by task, policy and seed). Returns it resolved."""
    return check_output_dir(directory, flag, force=True)


# ----------------------------------------------------------------------------- text
_FONTS: dict[int, object] = {}


def _font(size: int):
    from PIL import ImageFont

    if size not in _FONTS:
        try:
            _FONTS[size] = ImageFont.load_default(size=size)
        except TypeError:  # Pillow < 10.1: a fixed bitmap font
            _FONTS[size] = ImageFont.load_default()
    return _FONTS[size]


def draw_text(frame: np.ndarray, lines: list[tuple[str, tuple[int, int, int]]], *, bottom: bool = False) -> np.ndarray:
    """``frame`` (H, W, 3 uint8) with ``lines`` of (text, rgb) on a dark band at the top or bottom."""
    from PIL import Image, ImageDraw

    h = frame.shape[0]
    size = max(10, h // 18)
    font = _font(size)
    img = Image.fromarray(frame)
    draw = ImageDraw.Draw(img, "RGBA")
    pad, step = 4, size + 4
    band = pad * 2 + step * len(lines)
    y0 = h - band if bottom else 0
    draw.rectangle([0, y0, frame.shape[1], y0 + band], fill=(0, 0, 0, 150))
    for i, (text, rgb) in enumerate(lines):
        draw.text((pad + 2, y0 + pad + i * step), text, fill=rgb, font=font)
    return np.asarray(img)


def _wrap(text: str, width: int) -> list[str]:
    out, line = [], ""
    for word in text.split():
        if line and len(line) + 1 + len(word) > width:
            out.append(line)
            line = word
        else:
            line = f"{line} {word}".strip()
    return out + ([line] if line else [])


# ----------------------------------------------------------------------------- recorder
class TrialVideo:
    """Record one trial: use :meth:`on_tick` as run_trial's ``on_tick``, then call :meth:`finish`."""

    def __init__(self, spec: VideoSpec, task: str, policy: str, seed: int):
        self.spec, self.task, self.policy, self.seed = spec, task, policy, seed
        self.path = spec.path_for(task, policy, seed)
        self.n_frames = 0  # written + held
        self.render_time = 0.0  # [s] wall time spent rendering and encoding
        self._renderer = None
        self._writer = None
        self._partial: Path | None = None  # the encoder's file until finish() renames it to ``path``
        self._t0: float | None = None  # sim time [s] of the first tick
        self._held: deque[np.ndarray] = deque()
        self._hold = max(1, int(round(ANNOTATE_S * spec.fps)))
        self.error: str | None = None  # the fault that stopped recording mid-trial, if any

    # -- rendering
    def _render(self, scene) -> np.ndarray:
        import mujoco

        if self._renderer is None:
            from .offscreen import ensure_buffer  # mujoco's GL side, loaded with the first frame

            ensure_buffer(scene.model, self.spec.width, self.spec.height)
            scene.model.vis.quality.offsamples = self.spec.msaa
            self._renderer = mujoco.Renderer(scene.model, height=self.spec.height, width=self.spec.width)
            self._tcp = scene.robot_ids.tcp_site
        r = self._renderer
        r.update_scene(scene.data, camera=self.spec.camera)
        views = [r.render()]
        if self.spec.wrist:
            d = scene.data
            R, p = d.site_xmat[self._tcp].reshape(3, 3), d.site_xpos[self._tcp]
            eye, target = p + R @ WRIST_EYE_TCP, p + R @ WRIST_TARGET_TCP
            fwd = (target - eye) / np.linalg.norm(target - eye)
            up = -R[:, 0] - (-R[:, 0] @ fwd) * fwd  # the side the camera sits on is "up"
            up /= np.linalg.norm(up)
            for cam in r.scene.camera:  # both eyes of the (mono) GL camera
                cam.pos[:], cam.forward[:], cam.up[:] = eye, fwd, up
            wrist = r.render()
            views.append(draw_text(wrist, [("wrist", (255, 255, 255))]))
        return np.concatenate(views, axis=1) if len(views) > 1 else views[0]

    def _emit(self, frame: np.ndarray) -> None:
        self._held.append(frame)
        self.n_frames += 1
        while len(self._held) > self._hold:
            self._write(self._held.popleft())

    def _write(self, frame: np.ndarray) -> None:
        if self._writer is None:
            import imageio.v2 as imageio

            # a fresh name created exclusively (a link planted at the final name is replaced at the end, never
            # written through), renamed over the final name only once the video is whole
            fd, tmp = create_fresh(self.path, suffix=".mp4")  # the encoder picks its format by the suffix
            os.close(fd)
            self._partial = Path(tmp)
            self._writer = imageio.get_writer(tmp, fps=self.spec.fps, codec="libx264", quality=7,
                                              macro_block_size=2, ffmpeg_log_level="error")
        self._writer.append_data(frame)

    def _label(self, frame: np.ndarray, t: float) -> np.ndarray:
        return draw_text(frame, [(f"{self.task} / {self.policy}  seed {self.seed}  t={t:5.2f} s", (255, 255, 255))])

    def on_tick(self, scene) -> None:
        import time

        if self.error is not None:
            return
        t_sim = float(scene.data.time)
        if self._t0 is None:
            self._t0 = t_sim
        t = t_sim - self._t0
        if t + 1e-9 < self.n_frames / self.spec.fps:
            return
        w0 = time.perf_counter()
        try:
            self._emit(self._label(self._render(scene), t))
        except Exception as exc:  # a video fault must never reach the control loop: stop filming, keep the error
            self.error = f"at t={t:.2f} s: {type(exc).__name__}: {exc}"
            self._abort()
        self.render_time += time.perf_counter() - w0

    def finish(self, success: bool, failure: str | None, detail: str = "", scene=None) -> Path:
        """Write the outcome on the held-back frames, flush and close; returns the mp4's path.

        A trial that ended before its first tick (e.g. ``unreachable``) has no frames: pass
        ``scene`` (its initial state) to get a 1 s still with the outcome instead.
        """
        import time

        if self.error is not None:
            self.close()
            raise InfrastructureError(f"video {self.path} failed {self.error}; the trial itself ran unchanged")
        w0 = time.perf_counter()
        try:
            if self.n_frames == 0 and scene is not None:
                still = self._label(self._render(scene), 0.0)
                for _ in range(self._hold):
                    self._emit(still)
            if success:
                lines = [("SUCCESS", (80, 255, 80))]
            else:
                cols = max(20, (self.spec.width * (2 if self.spec.wrist else 1)) // max(6, self.spec.height // 30))
                lines = [(f"FAIL: {failure or '?'}", (255, 80, 80))] + [(s, (255, 220, 200)) for s in _wrap(detail, cols)[:2]]
            while self._held:
                self._write(draw_text(self._held.popleft(), lines, bottom=True))
            self.close(keep_partial=True)
            if self._partial is not None:
                os.replace(self._partial, self.path)
                self._partial = None
        except Exception as exc:  # renderer, encoder or disk: the machine's fault, reported apart from the trial
            raise InfrastructureError(f"video {self.path} failed while finishing: {type(exc).__name__}: {exc}") from exc
        finally:
            self.close()
            self.render_time += time.perf_counter() - w0
        return self.path

    def _abort(self) -> None:
        """Drop the held frames and close everything, ignoring further faults (the first error is kept)."""
        self._held.clear()
        try:
            self.close()
        except Exception:
            self._writer = self._renderer = None

    def close(self, keep_partial: bool = False) -> None:
        """Release the encoder and renderer. A video not yet renamed into place is removed (a half video never
        lies under any name) unless ``keep_partial`` (finish, about to rename it)."""
        writer, renderer = self._writer, self._renderer
        self._writer = self._renderer = None
        try:
            if writer is not None:
                writer.close()
        finally:
            try:
                if renderer is not None:
                    renderer.close()
            finally:
                if not keep_partial and self._partial is not None:
                    self._partial.unlink(missing_ok=True)
                    self._partial = None
