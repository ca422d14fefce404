"""Progress lines of long loops: a line per tenth of the work in a log, one line rewritten in place on a terminal."""
import io

from training.common.progress import Progress


class Terminal(io.StringIO):
    def isatty(self):
        return True


def test_a_log_gets_a_line_per_tenth_of_the_work():
    out = io.StringIO()
    with Progress(4536, "evaluate nmpc", "h", stream=out) as bar:
        for _ in range(4536):
            bar.update(note="economic cost so far 0.9")
    lines = out.getvalue().splitlines()
    assert len(lines) == 10 and lines[-1].startswith("evaluate nmpc: 4536/4536 h (100 %)")
    assert "s left | economic cost so far 0.9" in lines[0]


def test_a_terminal_gets_one_line_rewritten_and_disabled_prints_nothing():
    out = Terminal()
    with Progress(3, "rollout", stream=out) as bar:
        for _ in range(3):
            bar.update()
    text = out.getvalue()
    assert text.startswith("\r") and text.endswith("\n") and text.count("\n") == 1 and "3/3 (100 %)" in text
    quiet = io.StringIO()
    with Progress(3, "rollout", stream=quiet, enabled=False) as bar:
        bar.update(3)
    assert quiet.getvalue() == ""
