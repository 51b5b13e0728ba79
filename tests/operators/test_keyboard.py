"""The keyboard operator driven through tmux, as a person types: a real terminal, real key presses."""

from __future__ import annotations

import json
import shutil
import subprocess
import sys
import textwrap
import time
import uuid
from pathlib import Path

import numpy as np
import pytest

from ilsa.exceptions import OperatorError
from ilsa.operators import KeyboardOperator
from ilsa.state import POS_STEP

REPO = Path(__file__).resolve().parents[2]

DRIVER = textwrap.dedent("""
    import json, sys
    sys.path.insert(0, {repo!r})
    import numpy as np
    from ilsa.operators import KeyboardOperator
    from ilsa.tasks import get_task
    from ilsa.trial import run_trial
    from tests.operators.fakes import KinematicRobot

    out = sys.argv[1]
    task = get_task("cereal")
    layout = task.sample_layouts(0, 1)[0]
    robot = KinematicRobot(task)
    op = KeyboardOperator(hold_s=0.3)
    ready = lambda rec, obs, ev: open(out + ".ready", "w").close() if len(robot.commands) == 1 else None
    try:
        res = run_trial(robot, task, layout, "teleop", op, max_time_s=60.0, on_step=ready)
    finally:
        op.close()
    json.dump({{"start": list(layout.start_pos), "end": robot.pos.tolist(),
               "grippers": [c.gripper for c in robot.commands], "aborted": res.summary.aborted,
               "steps": res.summary.steps}}, open(out, "w"))
    print("done")
    input()
""")


def _wait_for(path: Path, timeout: float) -> bool:
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        if path.exists():
            return True
        time.sleep(0.05)
    return False


@pytest.mark.skipif(shutil.which("tmux") is None, reason="tmux is not installed")
@pytest.mark.timeout(120)
def test_keys_typed_into_a_tmux_terminal_move_the_arm_and_toggle_the_gripper(tmp_path):
    script = tmp_path / "drive.py"
    script.write_text(DRIVER.format(repo=str(REPO)))
    out = tmp_path / "out.json"
    session = f"ilsa-kb-{uuid.uuid4().hex[:8]}"
    subprocess.run(["tmux", "new-session", "-d", "-s", session, "-x", "200", "-y", "20",
                    f"{sys.executable} {script} {out}"], check=True)
    try:
        assert _wait_for(Path(str(out) + ".ready"), 60), "the keyboard trial did not start"
        t_ready = time.monotonic()
        for _ in range(6):  # six presses of 'w' (+x), each moving for hold_s = 0.3 s
            subprocess.run(["tmux", "send-keys", "-t", session, "w"], check=True)
            time.sleep(0.15)
        time.sleep(0.6)
        subprocess.run(["tmux", "send-keys", "-t", session, "Space"], check=True)
        time.sleep(0.3)
        pane = subprocess.run(["tmux", "capture-pane", "-p", "-t", session], capture_output=True, text=True).stdout
        subprocess.run(["tmux", "send-keys", "-t", session, "q"], check=True)
        elapsed = time.monotonic() - t_ready
        assert _wait_for(out, 30), f"the trial did not end on 'q'; screen:\n{pane}"
        time.sleep(0.2)
        res = json.loads(out.read_text())
    finally:
        subprocess.run(["tmux", "kill-session", "-t", session], capture_output=True)
    moved = np.asarray(res["end"]) - np.asarray(res["start"])
    # 6 presses over ~1.5 s: at least the 0.3 s of one press, at most all steps, only along +x
    assert 6 * POS_STEP <= moved[0] <= res["steps"] * POS_STEP
    assert abs(moved[1]) < 1e-9 and abs(moved[2]) < 1e-9
    assert res["grippers"][-1] == 1.0 and res["grippers"][0] == 0.0
    assert res["aborted"]
    # paced in real time: one 50 ms control period per step (loose bounds: a shared machine)
    assert 0.6 * elapsed <= res["steps"] * 0.05 <= 1.3 * elapsed + 0.2
    assert "[teleop]" in pane and "reach_cup" in pane  # the status line


def test_without_a_terminal_the_keyboard_operator_says_so(tmp_path):
    with open(tmp_path / "f", "w+") as f:
        with pytest.raises(OperatorError, match="the keyboard operator needs a terminal, but its input is not a TTY"):
            KeyboardOperator(fd=f.fileno())


def test_the_status_line_is_ended_once_before_anything_else_is_printed():
    import io

    op = object.__new__(KeyboardOperator)  # no terminal needed: only the status line's bookkeeping
    op.status, op.out, op._saved, op._status_open = True, io.StringIO(), None, False
    op.end_status_line()
    assert op.out.getvalue() == ""  # nothing shown yet: nothing to end
    op.out.write("\r[teleop] t=   1.0s ...")
    op._status_open = True
    op.end_status_line()
    op.end_status_line()
    op.close()
    assert op.out.getvalue() == "\r[teleop] t=   1.0s ...\n"


def _status_lines_on_a_terminal(columns: int, steps: int = 3) -> str:
    """What the keyboard operator's status line writes to a terminal `columns` wide over `steps` steps."""
    import fcntl
    import os
    import select
    import struct
    import termios
    from types import SimpleNamespace

    master, slave = os.openpty()
    fcntl.ioctl(slave, termios.TIOCSWINSZ, struct.pack("HHHH", 24, columns, 0, 0))
    out = os.fdopen(os.dup(slave), "w")
    try:
        op = KeyboardOperator(fd=slave, out=out, realtime=False)
        op.reset(SimpleNamespace(phase_names=("reach_cup",)), None, "teleop", 0.05)
        for i in range(steps):
            obs = SimpleNamespace(phase=0, time_s=0.05 * i, ee_pos=np.zeros(3), gripper=0.0)
            op.act(obs, None, None)
        op.close()
        chunks = []
        while select.select([master], [], [], 0.2)[0]:
            chunks.append(os.read(master, 65536))
        return b"".join(chunks).decode()
    finally:
        out.close()
        os.close(slave)
        os.close(master)


def test_the_status_line_fits_an_80_column_terminal_so_it_is_rewritten_in_place():
    # 160 characters in an 80-column terminal wrapped: "\r" rewrote only the last row, so every
    # control step (20 a second) added a row and the screen scrolled away
    shown = _status_lines_on_a_terminal(80)
    rows = shown.replace("\r\n", "\n").replace("\r", "\n").split("\n")
    assert max(len(r) for r in rows) <= 79, rows
    assert shown.count("w/s x") == 1  # the key help, once, on a line of its own
    assert shown.count("[teleop] t=") == 3 and "reach_cup" in shown


def test_a_wide_terminal_shows_the_key_help_on_the_status_line():
    shown = _status_lines_on_a_terminal(200)
    assert shown.count("w/s x") == 3 and shown.count("\n") == 1  # only close() ends the line


def test_a_terminal_left_in_cbreak_by_a_killed_session_is_given_back_in_line_mode():
    """kill -9 in a keyboard trial runs no clean-up, so the terminal stays in cbreak mode (no echo).
    The resumed session's operator must not save that state and restore it at the end."""
    import os
    import termios
    import tty
    from types import SimpleNamespace

    master, slave = os.openpty()
    try:
        tty.setcbreak(slave)  # what the killed session left
        op = KeyboardOperator(fd=slave, realtime=False, status=False)
        op.reset(SimpleNamespace(phase_names=("reach_cup",)), None, "teleop", 0.05)
        op.act(SimpleNamespace(phase=0, time_s=0.0, ee_pos=np.zeros(3), gripper=0.0), None, None)
        assert not termios.tcgetattr(slave)[3] & termios.ICANON  # cbreak during the trial
        op.close()
        lflag = termios.tcgetattr(slave)[3]
        assert lflag & termios.ICANON and lflag & termios.ECHO
    finally:
        os.close(slave)
        os.close(master)
