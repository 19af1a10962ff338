"""Progress bars: on a terminal only, silenced by --quiet, never on stdout."""

import io

from pipeline.core import progress
from pipeline.cli import main


class Terminal(io.StringIO):
    def isatty(self):
        return True


def test_bars_show_on_a_terminal_and_not_in_a_pipe(monkeypatch):
    terminal = Terminal()
    monkeypatch.setattr("sys.stderr", terminal)
    progress.set_quiet(False)
    assert list(progress.steps(range(3), "work", total=3)) == [0, 1, 2]
    assert "work" in terminal.getvalue()
    piped = io.StringIO()
    monkeypatch.setattr("sys.stderr", piped)
    assert list(progress.steps(range(3), "work")) == [0, 1, 2] and piped.getvalue() == ""


def test_quiet_silences_the_bars(monkeypatch):
    terminal = Terminal()
    monkeypatch.setattr("sys.stderr", terminal)
    try:
        assert main(["scale", "--quiet"]) == 0  # the flag after the command, as after any
        assert not progress.enabled()
        assert list(progress.steps(range(2), "work")) == [0, 1] and terminal.getvalue() == ""
        assert main(["--quiet", "scale"]) == 0  # and before it
    finally:
        progress.set_quiet(False)
