"""Progress bars and details: only with --verbose, bars only on a terminal, silenced by --quiet, never on stdout."""

import io

from pipeline.core import progress
from pipeline.cli import main


class Terminal(io.StringIO):
    def isatty(self):
        return True


def test_bars_show_with_verbose_on_a_terminal_and_not_in_a_pipe(monkeypatch):
    terminal = Terminal()
    monkeypatch.setattr("sys.stderr", terminal)
    progress.set_quiet(False)
    try:
        progress.set_verbose(False)
        assert list(progress.steps(range(3), "work", total=3)) == [0, 1, 2] and terminal.getvalue() == ""
        progress.set_verbose(True)
        assert list(progress.steps(range(3), "work", total=3)) == [0, 1, 2]
        assert "work" in terminal.getvalue()
        piped = io.StringIO()
        monkeypatch.setattr("sys.stderr", piped)
        assert list(progress.steps(range(3), "work")) == [0, 1, 2] and piped.getvalue() == ""
    finally:
        progress.set_verbose(False)


def test_info_lines_only_with_verbose(monkeypatch):
    piped = io.StringIO()
    monkeypatch.setattr("sys.stderr", piped)
    try:
        progress.set_verbose(False)
        progress.info("detail")
        assert piped.getvalue() == ""
        progress.set_verbose(True)
        progress.info("detail")
        assert piped.getvalue() == "detail\n"
    finally:
        progress.set_verbose(False)


def test_quiet_silences_the_bars(monkeypatch):
    terminal = Terminal()
    monkeypatch.setattr("sys.stderr", terminal)
    try:
        assert main(["scale", "--quiet", "--verbose"]) == 0  # the flags after the command, as after any
        assert not progress.enabled()
        assert list(progress.steps(range(2), "work")) == [0, 1] and terminal.getvalue() == ""
        assert main(["--quiet", "scale"]) == 0  # and before it
    finally:
        progress.set_quiet(False)
        progress.set_verbose(False)
