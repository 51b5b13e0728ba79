"""Review 21, a coordinator running a session with a person at the keyboard (and a gamepad that is
not plugged in): arrow and function keys, keys typed after a trial's last step, Ctrl-Z and Ctrl-S
at the keyboard, pygame's start-up noise, an empty --view-url."""

from __future__ import annotations

import io
import os
import pty
import select
import sys
import termios
import time

import pytest

from ilsa.operators import KeyboardOperator


class _Task:
    name = "cereal"
    phase_names = ()


@pytest.fixture
def term():
    """A pseudo-terminal: (master fd, slave fd), closed afterwards."""
    m, s = pty.openpty()
    yield m, s
    os.close(m)
    os.close(s)


def _operator_in_a_trial(s: int) -> KeyboardOperator:
    op = KeyboardOperator(fd=s, out=io.StringIO(), realtime=False, status=False)
    op.reset(_Task(), None, "teleop", 0.05)
    return op


def _press(m: int, keys: bytes) -> None:
    os.write(m, keys)
    time.sleep(0.05)


@pytest.mark.parametrize("name, seq", [("Up", b"\x1b[A"), ("Down", b"\x1b[B"), ("Right", b"\x1b[C"),
                                       ("Left", b"\x1b[D"), ("F1", b"\x1bOP"), ("F5", b"\x1b[15~"),
                                       ("Delete", b"\x1b[3~"), ("PageUp", b"\x1b[5~"), ("Home", b"\x1b[1~"),
                                       ("console F4", b"\x1b[[D")])
def test_arrow_and_function_keys_neither_move_the_arm_nor_change_its_speed(term, name, seq):
    # Up arrow (ESC [ A) moved the arm left as an 'a', Left (ESC [ D) right as a 'd'; F5 (ESC [ 1 5 ~)
    # set the speed to 0.5 and Delete (ESC [ 3 ~) to 0.3, as if the digits had been typed
    m, s = term
    op = _operator_in_a_trial(s)
    try:
        _press(m, seq)
        ui = op.act(None, None, None)
        assert not ui.translation.any() and not ui.rotation.any() and op.magnitude == 1.0, name
        _press(m, b"w")  # the keys after it still work
        assert op.act(None, None, None).translation[0] == 1.0
    finally:
        op.close()


def test_an_escape_sequence_split_across_two_reads_is_still_ignored(term):
    m, s = term
    op = _operator_in_a_trial(s)
    try:
        _press(m, b"\x1b[")
        op.act(None, None, None)
        _press(m, b"D")
        assert not op.act(None, None, None).translation.any()
        _press(m, b"\x1bd")  # a lone Escape, then d: the d counts
        assert op.act(None, None, None).translation[1] == -1.0
    finally:
        op.close()


def test_keys_typed_after_the_trials_last_step_do_not_answer_the_next_prompt(term):
    # an Enter pressed while the trial's log was finished and the model updated stayed in the
    # terminal's input: the next "Enter = start" prompt read it and started the next trial unasked
    # (and a "5" + Enter would have answered a Likert item)
    m, s = term
    op = _operator_in_a_trial(s)
    op.act(None, None, None)
    _press(m, b"q5\n")
    op.close()
    assert not select.select([s], [], [], 0.1)[0]


def _to_line_mode(fd: int) -> None:
    attrs = termios.tcgetattr(fd)
    attrs[3] |= termios.ICANON | termios.ECHO
    termios.tcsetattr(fd, termios.TCSANOW, attrs)


def test_after_ctrl_z_and_fg_the_keys_still_move_the_arm(term):
    # the shell gives a stopped job's terminal back in line mode: after `fg` the participant's
    # keys were echoed and buffered until Enter, and the arm no longer moved for the rest of the trial
    m, s = term
    op = _operator_in_a_trial(s)
    try:
        _to_line_mode(s)  # what the shell did while the session was stopped
        op.act(None, None, None)
        _press(m, b"w")
        assert op.act(None, None, None).translation[0] == 1.0
    finally:
        op.close()
    assert termios.tcgetattr(s)[3] & termios.ICANON  # and given back in line mode


def test_ctrl_s_during_a_trial_does_not_freeze_it(term):
    # with the terminal's flow control on, Ctrl-S stopped its output: the status line's next write
    # blocked and the whole trial froze, silently, until someone knew to press Ctrl-Q
    m, s = term
    before = termios.tcgetattr(s)[0] & termios.IXON
    op = _operator_in_a_trial(s)
    try:
        assert not termios.tcgetattr(s)[0] & termios.IXON
        _press(m, b"\x13w")  # Ctrl-S is read as a key (ignored), not taken by the terminal
        assert op.act(None, None, None).translation[0] == 1.0
    finally:
        op.close()
    assert termios.tcgetattr(s)[0] & termios.IXON == before


# ------------------------------------------------------------------------------------ gamepad
def _fake_pygame(tmp_path, monkeypatch, init_body: str, seen: str = "{}") -> None:
    """A stand-in pygame package first on sys.path: `seen` (a dict literal, evaluated at import) and
    an `init()` running `init_body`; SDL sees no gamepad."""
    pkg = tmp_path / "fakepg" / "pygame"
    pkg.mkdir(parents=True)
    (pkg / "__init__.py").write_text(
        f"import os, types\nseen = {seen}\ndef init():\n{init_body}    return (1, 0)\n"
        "joystick = types.SimpleNamespace(init=lambda: None, get_count=lambda: 0)\n")
    monkeypatch.syspath_prepend(str(tmp_path / "fakepg"))
    monkeypatch.delitem(sys.modules, "pygame", raising=False)


def test_pygame_starts_quietly_without_a_display_or_sound_card(tmp_path, monkeypatch):
    # with pygame installed and no gamepad, the one-line error came after pygame's banner on
    # stdout ("pygame 2.6.1 ... Hello from the pygame community") and SDL's and ALSA's start-up
    # messages on stderr ("error: XDG_RUNTIME_DIR is invalid ...", "ALSA lib ... Unknown PCM default")
    from ilsa.exceptions import OperatorError
    from ilsa.operators import GamepadOperator

    _fake_pygame(tmp_path, monkeypatch, "    seen['video'] = os.environ.get('SDL_VIDEODRIVER')\n"
                 "    seen['audio'] = os.environ.get('SDL_AUDIODRIVER')\n",
                 seen="{'import': os.environ.get('PYGAME_HIDE_SUPPORT_PROMPT')}")
    for var in ("DISPLAY", "WAYLAND_DISPLAY", "PYGAME_HIDE_SUPPORT_PROMPT", "SDL_VIDEODRIVER", "SDL_AUDIODRIVER"):
        monkeypatch.delenv(var, raising=False)
    with pytest.raises(OperatorError, match="no gamepad found"):
        GamepadOperator()
    seen = sys.modules["pygame"].seen
    assert seen == {"import": "1", "video": "dummy", "audio": "dummy"}
    # what the session's later child processes inherit is as it was
    assert "SDL_VIDEODRIVER" not in os.environ and "SDL_AUDIODRIVER" not in os.environ


def test_the_banner_switch_is_set_for_pygames_import_only(tmp_path, monkeypatch):
    # PYGAME_HIDE_SUPPORT_PROMPT was set for the rest of the session (os.environ.setdefault), so
    # every child process it starts inherited it, unlike the SDL drivers, which are given back
    from ilsa.exceptions import OperatorError
    from ilsa.operators import GamepadOperator

    _fake_pygame(tmp_path, monkeypatch, "", seen="{'import': os.environ.get('PYGAME_HIDE_SUPPORT_PROMPT')}")
    monkeypatch.delenv("PYGAME_HIDE_SUPPORT_PROMPT", raising=False)
    with pytest.raises(OperatorError, match="no gamepad found"):
        GamepadOperator()
    assert sys.modules["pygame"].seen == {"import": "1"}
    assert "PYGAME_HIDE_SUPPORT_PROMPT" not in os.environ
    monkeypatch.setenv("PYGAME_HIDE_SUPPORT_PROMPT", "0")  # one the coordinator set is left alone
    monkeypatch.delitem(sys.modules, "pygame")
    with pytest.raises(OperatorError):
        GamepadOperator()
    assert sys.modules["pygame"].seen == {"import": "0"} and os.environ["PYGAME_HIDE_SUPPORT_PROMPT"] == "0"


def test_a_video_driver_the_coordinator_chose_is_kept(tmp_path, monkeypatch):
    from ilsa.exceptions import OperatorError
    from ilsa.operators import GamepadOperator

    _fake_pygame(tmp_path, monkeypatch, "    seen['video'] = os.environ.get('SDL_VIDEODRIVER')\n")
    monkeypatch.setenv("SDL_VIDEODRIVER", "x11")
    with pytest.raises(OperatorError):
        GamepadOperator()
    assert sys.modules["pygame"].seen == {"video": "x11"}
    assert os.environ["SDL_VIDEODRIVER"] == "x11"


# ------------------------------------------------------------------------------------ --view-url
@pytest.mark.parametrize("url", ["", "  "])
def test_an_empty_view_url_is_named_as_empty(tmp_path, monkeypatch, capsys, url):
    # `--view-url "$VIEWER"` with the variable unset read as no address at all: the error spoke of
    # a missing display and told the coordinator to pass a URL, which they had
    from tests.study.test_commands import init_teleop_study, invoke
    from tests.study.test_coordinator_cli import run_main

    d = init_teleop_study(tmp_path)
    pid = invoke("enroll", d).output.strip().splitlines()[-1]
    capsys.readouterr()
    assert run_main(monkeypatch, "session", d, "--participant", pid, "--view-url", url) == 2
    err = capsys.readouterr().err
    assert err == ("error: --view-url is empty; give a running Rerun viewer's address, e.g. "
                   "rerun+http://HOST:9876/proxy, or leave --view-url out\n")
    assert "session_start" not in (d / "audit.jsonl").read_text()
