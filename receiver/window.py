"""A live window on the viewer's display (glfw, the optional `window` extra).

The window only owns the OS window and its GL context; drawing stays in `render`."""

from __future__ import annotations

import os
from collections.abc import Callable

from gazelink.errors import UserError
from gazelink.receiver.keys import KEYS, Action, action_for


class WindowUnavailable(UserError, RuntimeError):
    pass


def display_present() -> bool:
    return bool(os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY"))


def glfw_installed() -> bool:
    try:
        import glfw  # noqa: F401
    except (ImportError, OSError):
        return False
    return True


def why_no_window() -> str | None:
    """What keeps a live window from opening here, as one line's reason; None: nothing."""
    if not glfw_installed():
        return "glfw is not installed (pip install 'gazelink[window]')"
    if not display_present():
        return "no display (DISPLAY/WAYLAND_DISPLAY unset)"
    return None


class Window:
    """A fixed-size window whose GL context is current after construction. Its keys are named
    and acted on as receiver.keys says: Esc or q closes it, F11 or f toggles full screen.

    `on_key` receives the other key presses by name: "0"–"9" (top row and keypad), " " (space)
    and the session's letters (c calibrate, s stereo, o overlay).
    `fullscreen` puts it on the primary monitor at that monitor's mode (for life-size sessions,
    give width/height equal to the monitor's resolution)."""

    def __init__(self, width: int, height: int, title: str, *, fullscreen: bool = False,
                 on_key: Callable[[str], object] | None = None) -> None:
        try:
            import glfw
        except (ImportError, OSError) as exc:
            raise WindowUnavailable(f"no window support ({exc}); pip install 'gazelink[window]'") from None
        self._glfw = glfw
        if not glfw.init():
            raise WindowUnavailable("cannot open a window: glfw found no usable display")
        glfw.window_hint(glfw.CONTEXT_VERSION_MAJOR, 3)
        glfw.window_hint(glfw.CONTEXT_VERSION_MINOR, 3)
        glfw.window_hint(glfw.OPENGL_PROFILE, glfw.OPENGL_CORE_PROFILE)
        glfw.window_hint(glfw.RESIZABLE, False)
        monitor = glfw.get_primary_monitor() if fullscreen else None
        if fullscreen and not monitor:
            glfw.terminate()
            raise WindowUnavailable("cannot go full screen: no monitor found")
        self._win = glfw.create_window(width, height, title, monitor, None)
        if not self._win:
            glfw.terminate()
            raise WindowUnavailable("cannot open a window: no OpenGL 3.3 context on this display")
        glfw.make_context_current(self._win)
        glfw.swap_interval(0)  # the receive loop paces itself; vsync would add a frame of latency
        self._keys = {getattr(glfw, f"KEY_{d}"): str(d) for d in range(10)}
        self._keys |= {getattr(glfw, f"KEY_KP_{d}"): str(d) for d in range(10)}
        self._keys[glfw.KEY_SPACE] = " "
        self._keys[glfw.KEY_ESCAPE] = "escape"
        self._keys[glfw.KEY_F11] = "f11"
        self._keys |= {getattr(glfw, f"KEY_{k.upper()}"): k for k in KEYS if len(k) == 1}
        self._windowed = (width, height)
        #: where the keys that are not the window's own go (settable once the session exists)
        self.on_key = on_key
        glfw.set_key_callback(self._win, self._on_key)

    def _on_key(self, win: object, key: int, scancode: int, action: int, mods: int) -> None:
        if action == self._glfw.PRESS and key in self._keys:
            self.press(self._keys[key])

    def press(self, name: str) -> None:
        """One key, by name: the window's own actions here, the rest to `on_key`."""
        action = action_for(name)
        if action is Action.QUIT:
            self._glfw.set_window_should_close(self._win, True)
        elif action is Action.FULLSCREEN:
            self.toggle_fullscreen()
        elif self.on_key is not None:
            self.on_key(name)

    def toggle_fullscreen(self) -> None:
        """Onto the primary monitor at its mode, or back into a window of the first size (the
        rendered frame keeps its size: give the monitor's as --width/--height for life size)."""
        g = self._glfw
        if g.get_window_monitor(self._win):
            w, h = self._windowed
            g.set_window_monitor(self._win, None, 100, 100, w, h, 0)
            return
        monitor = g.get_primary_monitor()
        if monitor:
            mode = g.get_video_mode(monitor)
            g.set_window_monitor(self._win, monitor, 0, 0, mode.size.width, mode.size.height, mode.refresh_rate)

    def set_title(self, title: str) -> None:
        self._glfw.set_window_title(self._win, title)

    @property
    def closed(self) -> bool:
        return bool(self._glfw.window_should_close(self._win))

    def present(self) -> None:
        self._glfw.swap_buffers(self._win)
        self._glfw.poll_events()

    def close(self) -> None:
        self._glfw.destroy_window(self._win)
        self._glfw.terminate()
