"""Keyboard operator: a person at a plain terminal (a local console, ssh or tmux), paced in real time.

Keys (translation mode; in rotation mode the same keys command roll, pitch and yaw):

| key   | axis | meaning                     |   | key     | meaning                          |
|-------|------|-----------------------------|---|---------|----------------------------------|
| w / s | x    | forward / back              |   | space   | toggle the gripper               |
| a / d | y    | left / right                |   | tab     | toggle rotation mode             |
| r / f | z    | up / down                   |   | x       | stop all motion now              |
| 1..9, 0 | -  | stick magnitude 0.1..0.9, 1 |   | q       | quit the trial (recorded aborted)|

A terminal reports key presses, not releases, so a press moves its axis for `hold_s`; holding the
key down keeps it moving through the terminal's auto-repeat (`KEY_HOLD_S` covers the usual
auto-repeat delays). The keys a terminal sends as escape sequences (arrows, function keys, Home,
Delete...) do nothing: they are not read as the letters and digits they end with (Up is ESC [ A,
F5 ESC [ 1 5 ~). The terminal is put in cbreak mode (no echo, no line buffering) for the trial
and restored on `close()`, also after an exception, dropping the keys typed since the last step
(they would otherwise answer the session's next prompt); a trial stopped by Ctrl-Z and
continued (`fg`) is put back in cbreak mode at its next step. Flow control is off for the trial, so
a Ctrl-S does not stop the terminal's output (which would freeze the trial at the status line's
next write until a Ctrl-Q). A terminal that a killed session left in cbreak mode is given back in
line mode with echo by the next session's `close()`.
"""

from __future__ import annotations

import os
import select
import sys
import time
from typing import IO, TYPE_CHECKING

import numpy as np

from ilsa.exceptions import ConfigError, OperatorError, TerminalHungUp
from ilsa.operators.base import UserInput

if TYPE_CHECKING:
    from ilsa.records import StepRecord
    from ilsa.robot import Observation, StepEvents
    from ilsa.tasks.base import Layout, TaskSpec

KEY_HOLD_S = 0.7
"""[s] how long one key press keeps its axis moving: longer than common auto-repeat delays (X11's
default is 660 ms, Windows' 500 ms), so a held key moves without a stutter."""
AXIS_KEYS: dict[str, tuple[int, float]] = {
    "w": (0, +1.0), "s": (0, -1.0),
    "a": (1, +1.0), "d": (1, -1.0),
    "r": (2, +1.0), "f": (2, -1.0),
}
"""Key -> (axis, sign)."""
HELP = "w/s x  a/d y  r/f z  space grip  tab rot  1-0 speed  x stop  q quit"


def _line_mode(attrs: list) -> list:
    """Terminal attributes (`termios.tcgetattr`) with line mode and echo on: a terminal left in
    cbreak mode by a killed session is given back usable."""
    import termios

    attrs = list(attrs)
    attrs[3] |= termios.ICANON | termios.ECHO
    return attrs


class KeyboardOperator:
    """Reads keys from a terminal without blocking; `act` waits out the rest of the control period.

    `fd`: the terminal's file descriptor (default: standard input); `out`: where the status line
    goes (default: standard error); `hold_s`: [s] motion per key press; `magnitude`: initial stick
    magnitude in (0, 1]; `realtime`: pace `act` to one control period per call.
    """

    kind = "keyboard"

    def __init__(self, fd: int | None = None, out: IO[str] | None = None, hold_s: float = KEY_HOLD_S,
                 magnitude: float = 1.0, realtime: bool = True, status: bool = True) -> None:
        if not 0.0 < magnitude <= 1.0:
            raise ConfigError(f"keyboard magnitude must be in (0, 1], got {magnitude}")
        if hold_s <= 0:
            raise ConfigError(f"keyboard hold_s must be > 0 s, got {hold_s}")
        self.fd = sys.stdin.fileno() if fd is None else fd
        if not os.isatty(self.fd):
            raise OperatorError("the keyboard operator needs a terminal, but its input is not a TTY "
                                "(run it in a terminal or under tmux, or use --operator sim)")
        self.out = out if out is not None else sys.stderr
        self.hold_s, self.magnitude, self.realtime, self.status = hold_s, magnitude, realtime, status
        self._status_open = False  # a status line is on screen, not yet ended
        self._help_shown = False  # the key help was given on a line of its own this trial (narrow terminal)
        self._saved: list | None = None
        self._escape = ""  # an escape sequence cut by the end of the last read, completed by the next
        self._held_until = np.zeros(3)  # [s, monotonic] per axis
        self._sign = np.zeros(3)
        self._mode = False
        self._deadline = 0.0
        self._dt = 0.05

    # -- terminal ---------------------------------------------------------------------------
    def _enter(self) -> None:
        if self._saved is not None:
            return
        import termios

        # what to give back at the end is line mode with echo, also when a killed session (kill -9
        # runs no clean-up) left the terminal in cbreak
        self._saved = _line_mode(termios.tcgetattr(self.fd))
        self._cbreak()

    def _cbreak(self) -> None:
        """Cbreak mode for the trial, with flow control (IXON) off: Ctrl-S is read as a key (and
        ignored), not taken by the terminal to stop the output the status line writes to."""
        import termios
        import tty

        tty.setcbreak(self.fd)
        attrs = termios.tcgetattr(self.fd)
        attrs[0] &= ~termios.IXON
        termios.tcsetattr(self.fd, termios.TCSANOW, attrs)

    def _keep_cbreak(self) -> None:
        """Back to cbreak mode if the terminal went to line mode during the trial: a shell gives a
        job stopped by Ctrl-Z its terminal back in line mode at `fg`, and the keys were then
        echoed and held until Enter, the arm no longer moving for the rest of the trial."""
        import termios

        try:
            if termios.tcgetattr(self.fd)[3] & termios.ICANON:
                self._cbreak()
        except (termios.error, OSError):  # not a terminal any more (closed, hung up)
            pass

    def close(self) -> None:
        """Restore the terminal settings and end the status line. Outside a trial, a terminal that
        a killed session left in cbreak mode is given back in line mode with echo (the session
        calls this before its prompts, which would otherwise be typed blind, without line editing)."""
        if self._saved is not None:
            import termios

            # TCSAFLUSH: keys typed after the trial's last step (while its log was finished, the
            # model updated) are dropped, not left for the next prompt, where an Enter would
            # start the next trial unasked and "5" + Enter answer a Likert item
            termios.tcsetattr(self.fd, termios.TCSAFLUSH, self._saved)
            self._saved = None
            self.end_status_line()
        else:
            self._line_mode_if_left_in_cbreak()

    def _line_mode_if_left_in_cbreak(self) -> None:
        fd = getattr(self, "fd", None)  # None: an operator whose __init__ did not get that far
        if fd is None:
            return
        import termios

        try:
            attrs = termios.tcgetattr(fd)
            if not attrs[3] & termios.ICANON:
                termios.tcsetattr(fd, termios.TCSADRAIN, _line_mode(attrs))
        except (termios.error, OSError):  # not a terminal any more (closed, hung up)
            pass

    def end_status_line(self) -> None:
        """End the status line (once) so that what is printed next starts on a line of its own."""
        if self.status and self._status_open:
            self.out.write("\n")
            self.out.flush()
        self._status_open = False

    def __del__(self) -> None:  # a crash must not leave the terminal without echo
        try:
            self.close()
        except Exception:
            pass

    def _read_keys(self) -> str:
        """The keys typed since the last call. A terminal that reads as ready but gives end of file
        or an I/O error has hung up: `TerminalHungUp` (no key can come from it any more)."""
        chunks = []
        while select.select([self.fd], [], [], 0)[0]:
            try:
                data = os.read(self.fd, 1024)
            except OSError as e:  # EIO: the terminal hung up (its other end closed)
                raise TerminalHungUp(f"the keyboard's terminal failed ({e.strerror or e})") from None
            if not data:  # cbreak mode: Ctrl-D is a key, so an empty read is the terminal's end
                raise TerminalHungUp("the keyboard's terminal closed")
            chunks.append(data.decode("utf-8", errors="ignore"))
        return self._drop_escape_sequences("".join(chunks))

    def _drop_escape_sequences(self, text: str) -> str:
        """`text` without the escape sequences of arrows and function keys (CSI: ESC [ parameters
        final; SS3: ESC O letter; the Linux console's ESC [ [ letter). A sequence cut by the end
        of a read is completed by the next one; a lone ESC (the Escape key) is dropped by itself."""
        pending, self._escape = self._escape, ""
        if pending and not text:  # nothing came after it within a control step: a lone Escape
            return ""
        text = pending + text
        out, i, n = [], 0, len(text)
        while i < n:
            if text[i] != "\x1b":
                out.append(text[i])
                i += 1
                continue
            if i + 1 == n:  # ESC at the end: maybe the start of a sequence
                self._escape = text[i:]
                break
            if text[i + 1] == "O":  # SS3 (F1-F4, arrows in application mode): one more character
                if i + 2 == n:
                    self._escape = text[i:]
                    break
                i += 3
                continue
            if text[i + 1] != "[":  # a lone Escape followed by an ordinary key
                i += 1
                continue
            j = i + 2  # CSI: parameter and intermediate bytes, then one final byte in @..~
            if j < n and text[j] == "[":  # the Linux console's F1-F5: ESC [ [ A..E
                j += 1
            while j < n and not "@" <= text[j] <= "~":
                j += 1
            if j == n:
                self._escape = text[i:]
                break
            i = j + 1
        return "".join(out)

    # -- operator ---------------------------------------------------------------------------
    def reset(self, task: TaskSpec, layout: Layout, condition: str, control_dt: float,
              rng: np.random.Generator | None = None) -> None:
        self._enter()
        self._task, self._condition, self._dt = task, condition, float(control_dt)
        self._held_until[:] = 0.0
        self._sign[:] = 0.0
        self._mode = False
        self._help_shown = False
        self._read_keys()  # drop keys typed before the trial
        self._escape = ""
        self._deadline = time.monotonic() + self._dt

    def act(self, obs: Observation, events: StepEvents, last: StepRecord | None) -> UserInput:
        toggle = quit_ = False
        if self._saved is not None:
            self._keep_cbreak()
        now = time.monotonic()
        for ch in self._read_keys():
            c = ch.lower()
            if c in AXIS_KEYS:
                axis, sign = AXIS_KEYS[c]
                self._sign[axis] = sign
                self._held_until[axis] = now + self.hold_s
            elif c == " ":
                toggle = not toggle
            elif c == "\t":
                self._mode = not self._mode
                self._held_until[:] = 0.0
            elif c == "x":
                self._held_until[:] = 0.0
            elif c == "q":
                quit_ = True
            elif c.isdigit():
                self.magnitude = 1.0 if c == "0" else int(c) / 10.0
        sticks = np.where(self._held_until > now, self._sign * self.magnitude, 0.0)
        ui = UserInput(translation=np.zeros(3) if self._mode else sticks,
                       rotation=sticks if self._mode else np.zeros(3),
                       rotation_mode=self._mode, gripper_toggle=toggle, quit=quit_)
        if self.status:
            self._show(obs, last, ui)
        if self.realtime:
            wait = self._deadline - time.monotonic()
            if wait > 0:
                time.sleep(wait)
                self._deadline += self._dt
            else:  # fell behind: restart the clock rather than rush to catch up
                self._deadline = time.monotonic() + self._dt
        return ui

    def _show(self, obs: Observation, last: StepRecord | None, ui: UserInput) -> None:
        names = getattr(self._task, "phase_names", ())
        phase = names[obs.phase] if 0 <= obs.phase < len(names) else str(obs.phase)
        executed = last.executed.value if last is not None else "-"
        grip = "closed" if (last.gripper if last is not None else obs.gripper) >= 0.5 else "open"
        p = obs.ee_pos
        status = (f"[{self._condition}] t={obs.time_s:6.1f}s {phase:<13} "
                  f"{'ROT' if ui.rotation_mode else 'XYZ'} x{self.magnitude:.1f} grip={grip:<6} "
                  f"exec={executed:<6} ee=({p[0]:+.3f},{p[1]:+.3f},{p[2]:+.3f})")
        line = f"{status} | {HELP}"
        columns = self._columns()
        if columns is not None and len(line) >= columns:
            # a line as wide as the terminal wraps, and "\r" then rewrites only its last row: every
            # step would add rows. The help goes on a line of its own once, the status is cut to fit
            if not self._help_shown:
                self.end_status_line()
                self.out.write(HELP[:columns - 1] + "\n")
                self._help_shown = True
            line = status[:max(columns - 1, 1)]
        self.out.write("\r" + line)
        self.out.flush()
        self._status_open = True

    def _columns(self) -> int | None:
        """The width of the terminal the status line goes to (asked each step: it may be resized);
        None when `out` is not a terminal."""
        try:
            return os.get_terminal_size(self.out.fileno()).columns
        except (AttributeError, OSError, ValueError):  # io.UnsupportedOperation is both
            return None
