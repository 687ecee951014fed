"""Preflight of the offscreen OpenGL renderer that perception and videos need.

:func:`check_renderer` starts MuJoCo's offscreen renderer once, on a trivial model, and raises a clear
error when it cannot: a bad ``MUJOCO_GL`` value, a backend whose library is missing (``osmesa`` without
libOSMesa), no EGL device, ``glfw`` without a display. A front end calls it before the first trial that
scans or films, so a machine that cannot render fails at once instead of turning every trial into a
failure (rendering faults are infrastructure, not results).

MuJoCo reads ``MUJOCO_GL`` once, when it is first imported, and an unknown value makes that import
itself raise; so this module imports mujoco only inside :func:`check_renderer`, after checking the value.
"""

from __future__ import annotations

import os

from ..errors import ConfigError, InfrastructureError

BACKENDS = ("egl", "osmesa", "glfw")  # what MUJOCO_GL may name on Linux
_ALSO_ACCEPTED = ("glx",)  # MuJoCo's other Linux spelling of glfw
_DISABLED = ("disable", "disabled", "off", "false", "0")
_TRIVIAL_XML = '<mujoco><worldbody><light pos="0 0 1"/><geom type="sphere" size="0.1"/></worldbody></mujoco>'
_HINT = ("valid choices: egl (headless, GPU or Mesa EGL), osmesa (software, needs libOSMesa), "
         "glfw (needs a display)")

_OK: set[str] = set()  # backends that rendered once in this process


def gl_backend() -> str:
    """The ``MUJOCO_GL`` value in force, lower-cased ("" when unset: MuJoCo then uses glfw)."""
    return os.environ.get("MUJOCO_GL", "").strip().lower()


def _shown() -> str:
    return f"MUJOCO_GL={os.environ.get('MUJOCO_GL', '')!r}" if "MUJOCO_GL" in os.environ else "MUJOCO_GL unset (glfw)"


def check_gl_env(rendering: bool = True) -> str:
    """Check the ``MUJOCO_GL`` value without importing mujoco (an unknown value makes that import raise).

    Returns the value ("" when unset); :class:`~simassembly.errors.ConfigError` names a bad one and the valid
    choices. ``rendering=False``: a command that imports mujoco but never renders accepts "disabled" too.
    """
    import simassembly

    if simassembly.MUJOCO_GL_REJECTED is not None:  # set aside at import: MuJoCo itself would have raised
        raise ConfigError(f"MUJOCO_GL={simassembly.MUJOCO_GL_REJECTED!r} is not a rendering backend; {_HINT}")
    backend = gl_backend()
    if backend in _DISABLED:
        if rendering:
            raise ConfigError(f"{_shown()}: rendering is disabled, but the cameras and videos need it; {_HINT}")
        return backend
    if backend and backend not in BACKENDS + _ALSO_ACCEPTED:
        raise ConfigError(f"{_shown()} is not a rendering backend; {_HINT}")
    return backend


def check_renderer(width: int = 16, height: int = 16) -> str:
    """Render one ``width`` x ``height`` [px] frame offscreen; return the backend's name.

    Raises :class:`~simassembly.errors.ConfigError` when ``MUJOCO_GL`` is not a backend name, and
    :class:`~simassembly.errors.InfrastructureError` when the backend cannot start; both name the backend
    and the valid choices. A success is remembered for the rest of the process.
    """
    backend = check_gl_env()
    shown = _shown()
    if backend in _OK:
        return backend or "glfw"
    try:
        import mujoco
    except Exception as exc:  # MuJoCo's own import fails for some broken GL setups
        raise InfrastructureError(f"{shown}: mujoco cannot be imported with this backend "
                                  f"({type(exc).__name__}: {exc}); {_HINT}") from exc
    try:
        model = mujoco.MjModel.from_xml_string(_TRIVIAL_XML)
        renderer = mujoco.Renderer(model, height, width)
        try:
            renderer.update_scene(mujoco.MjData(model))
            frame = renderer.render()
        finally:
            renderer.close()
    except Exception as exc:  # PyOpenGL, EGL and MuJoCo each raise their own types
        raise InfrastructureError(f"{shown}: the offscreen renderer cannot start ({type(exc).__name__}: "
                                  f"{str(exc).strip().splitlines()[0] if str(exc).strip() else 'no detail'}); "
                                  f"{_HINT}") from exc
    if frame.shape != (height, width, 3):
        raise InfrastructureError(f"{shown}: the renderer returned a {frame.shape} frame for {height}x{width}; {_HINT}")
    _OK.add(backend)
    return backend or "glfw"
