"""The OpenGL backend for offscreen rendering: ``MUJOCO_GL`` if set, else EGL (probed in a child
process), else OSMesa; :func:`make_renderer` hands the chosen context class to ``mujoco.Renderer``."""


from __future__ import annotations

import importlib
import os
import subprocess
import sys

import mujoco

#: Offscreen backends tried in order when MUJOCO_GL is not set.
BACKENDS = ("egl", "osmesa")
#: Values of MUJOCO_GL that can render offscreen (glfw needs a display).
USABLE_MUJOCO_GL = ("egl", "osmesa", "glfw")

_INSTALL_HINT = ("on Debian/Ubuntu: apt-get install libegl1 libegl-mesa0 libgl1-mesa-dri (EGL) "
                 "or libosmesa6 (OSMesa)")

# Renders one frame of a one-sphere scene with MUJOCO_GL as set in the environment; exit 0 iff
# the frame is not blank. Run in a child process by _probe.
_PROBE = """
import mujoco
m = mujoco.MjModel.from_xml_string(
    "<mujoco><worldbody><light pos='0 0 2'/><geom type='sphere' size='0.5'/></worldbody></mujoco>")
d = mujoco.MjData(m)
mujoco.mj_forward(m, d)
r = mujoco.Renderer(m, 32, 32)
r.update_scene(d)
px = r.render()
r.close()
raise SystemExit(0 if px.any() else 3)
"""


class VideoUnavailable(RuntimeError):
    """No OpenGL backend or no H.264 encoder: the reason, in one line."""


def _one_line(exc: BaseException | str) -> str:
    text = str(exc).strip() or type(exc).__name__
    lines = [ln.strip() for ln in text.splitlines() if ln.strip()]
    return lines[-1] if lines else text


# ------------------------------------------------------------------------------- GL backend
_selected: tuple[str, type] | None = None


def _probe(name: str, timeout: float = 120.0) -> str | None:
    """None if ``MUJOCO_GL=name`` renders a non-blank frame in a child process, else why not."""
    env = dict(os.environ, MUJOCO_GL=name)
    env.pop("PYOPENGL_PLATFORM", None)
    if name != "glfw":
        env["PYOPENGL_PLATFORM"] = name
    try:
        p = subprocess.run([sys.executable, "-c", _PROBE], env=env, capture_output=True, text=True,
                           timeout=timeout)
    except (OSError, subprocess.TimeoutExpired) as exc:
        return _one_line(exc)
    if p.returncode == 0:
        return None
    if p.returncode == 3:
        return "renders blank frames"
    return _one_line(p.stderr or f"exit status {p.returncode}")


def _context_class(name: str) -> type:
    """The GLContext class of MuJoCo's backend module ``mujoco.<name>``, imported here."""
    return importlib.import_module(f"mujoco.{name}").GLContext


def select_backend(log=None) -> tuple[str, type]:
    """(name, GLContext class) of the backend to render with; once per process.

    Raises :class:`VideoUnavailable` with the reasons when no backend works.
    """
    global _selected
    if _selected is not None:
        return _selected
    user = os.environ.get("MUJOCO_GL", "").strip().lower()
    if user:
        if user not in USABLE_MUJOCO_GL:
            raise VideoUnavailable(f"MUJOCO_GL={user!r} cannot render offscreen: unset it (EGL, then "
                                   f"OSMesa) or set it to egl or osmesa")
        try:
            _selected = (user, _context_class(user))
        except Exception as exc:  # noqa: BLE001 - any import failure means this backend is unusable
            raise VideoUnavailable(f"MUJOCO_GL={user} is not usable: {_one_line(exc)} "
                                   f"({_INSTALL_HINT})") from None
        return _selected
    reasons = []
    for i, name in enumerate(BACKENDS):
        last = i == len(BACKENDS) - 1
        # The last candidate needs no child process: if its import fails nothing is left to try.
        why = None if last else _probe(name)
        if why is None:
            try:
                cls = _context_class(name)
            except Exception as exc:  # noqa: BLE001
                why = _one_line(exc)
            else:
                if reasons and log is not None:
                    log(f"video: EGL is not usable ({reasons[0].split(': ', 1)[1]}); rendering with "
                        f"{name} instead (software, slower)")
                _selected = (name, cls)
                return _selected
        reasons.append(f"{name}: {why}")
    raise VideoUnavailable("no OpenGL backend can render offscreen (" + "; ".join(reasons)
                           + f"); {_INSTALL_HINT}")


def make_renderer(model: mujoco.MjModel, width: int, height: int, log=None) -> mujoco.Renderer:
    """A :class:`mujoco.Renderer` on the backend of :func:`select_backend`."""
    name, cls = select_backend(log)
    glc = sys.modules[mujoco.Renderer.__module__].gl_context  # where Renderer looks up GLContext
    missing = object()
    saved = getattr(glc, "GLContext", missing)
    glc.GLContext = cls
    try:
        return mujoco.Renderer(model, height=height, width=width)
    except Exception as exc:  # noqa: BLE001
        raise VideoUnavailable(f"{name}: cannot create an OpenGL context: {_one_line(exc)} "
                               f"({_INSTALL_HINT})") from None
    finally:
        if saved is missing:
            del glc.GLContext
        else:
            glc.GLContext = saved


def _gl_renderer_name() -> str:
    """GL_RENDERER of the current context (e.g. 'llvmpipe (LLVM 15.0.6, 256 bits)'), or ''."""
    try:
        from OpenGL import GL

        name = GL.glGetString(GL.GL_RENDERER)
    except Exception:  # noqa: BLE001 - only informative
        return ""
    return name.decode(errors="replace") if isinstance(name, bytes) else str(name or "")


def _is_software(gl_renderer: str) -> bool:
    return any(s in gl_renderer.lower() for s in ("llvmpipe", "softpipe", "swrast", "software"))
