"""The jobs' progress board (evaluation.board) on a pseudo-terminal, a sizeless one and a log."""

from __future__ import annotations

import fcntl
import io
import os
import re
import struct
import termios

import pytest

from evaluation.board import JobBoard, terminal_width


@pytest.fixture
def pty():
    """``(writer stream, read-all function, set-width function)`` of a pseudo-terminal."""
    master, slave = os.openpty()
    stream = os.fdopen(slave, "w")
    os.set_blocking(master, False)

    def read() -> str:
        chunks = []
        while True:
            try:
                chunks.append(os.read(master, 65536))
            except BlockingIOError:
                return b"".join(chunks).decode(errors="replace")

    def set_width(columns: int) -> None:
        fcntl.ioctl(slave, termios.TIOCSWINSZ, struct.pack("HHHH", 24, columns, 0, 0))

    yield stream, read, set_width
    stream.close()
    os.close(master)


def test_the_bar_stays_within_the_terminal_width(pty):
    stream, read, set_width = pty
    set_width(80)
    assert terminal_width(stream) == 80
    said: list[str] = []
    board = JobBoard(3, said.append, stream=stream)
    assert not board.bar.disable
    for k in range(3):
        board.begin(f"P1-polyflap KDEF-GAEq fold {k} with a long name", "fitting")
    stream.flush()
    board.end("P1-polyflap KDEF-GAEq fold 0 with a long name")
    board.close()
    stream.flush()
    # each redraw of the bar: the text after a carriage return, escape codes left out
    lines = [re.sub(r"\x1b\[[0-9;]*[A-Za-z]", "", part) for part in re.split(r"[\r\n]", read())]
    drawn = [line for line in lines if "jobs" in line]
    assert drawn and max(len(line) for line in drawn) <= 80
    assert any("..." in line for line in drawn)  # the jobs' text was cut, not wrapped
    assert board.say == said.append  # a given log function still gets the runner's lines


def test_a_terminal_without_a_width_gets_log_lines(pty):
    stream, read, _ = pty  # a new pseudo-terminal reports 0 columns
    assert terminal_width(stream) is None
    said: list[str] = []
    board = JobBoard(2, said.append, stream=stream)
    assert board.bar.disable and board.say == said.append
    board.begin("P1-box KDEF-GAq fold 0", "fitting")
    assert board.end("P1-box KDEF-GAq fold 0")[0] == "job 1 of 2"
    board.close()
    stream.flush()
    assert "jobs" not in read()


def test_a_log_file_gets_no_bar():
    stream = io.StringIO()
    board = JobBoard(1, print, stream=stream)
    assert board.bar.disable and board.say is print
    board.begin("P2 oracle", "predicting")
    board.end("P2 oracle")
    board.close()
    assert stream.getvalue() == ""
