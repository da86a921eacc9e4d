"""The progress bar: redrawn on a terminal; elsewhere a line now and then and the last."""

from __future__ import annotations

import io

from sim.progress import Progress


class _Terminal(io.StringIO):
    def isatty(self) -> bool:
        return True


def test_off_a_terminal_only_the_finishing_line_is_written() -> None:
    """A redirected stderr got one line per update (~30 of a video's)."""
    stream = io.StringIO()
    progress = Progress(30, "video", stream=stream)
    for k in range(30):
        progress.advance(f"frame {k + 1}")
        if k < 29:
            assert stream.getvalue() == ""
    progress.advance("again", count=0)  # done already: nothing more
    lines = stream.getvalue().splitlines()
    assert len(lines) == 1 and lines[0].startswith("video [" + "#" * 28 + "] 30/30 ")
    assert lines[0].endswith(" frame 30")


def test_off_a_terminal_a_long_run_logs_a_line_now_and_then(monkeypatch) -> None:
    """A sweep of minutes logged to a file shows it moving: a line once LOG_EVERY_S has
    passed since the last, and the finishing one."""
    import sim.progress as progress_module

    clock = iter([0.0, 1.0, 31.0, 32.0, 70.0, 71.0])
    monkeypatch.setattr(progress_module.time, "perf_counter", lambda: next(clock))
    stream = io.StringIO()
    progress = Progress(5, "sweep", stream=stream)  # starts at 0 s
    for k in range(5):  # at 1, 31, 32, 70 and 71 s
        progress.advance(f"case {k + 1}")
    lines = stream.getvalue().splitlines()
    assert [line.split("] ")[1].split()[0] for line in lines] == ["2/5", "4/5", "5/5"]


def test_on_a_terminal_every_update_redraws_one_line() -> None:
    stream = _Terminal()
    progress = Progress(4, "sweep", stream=stream)
    for k in range(4):
        progress.advance(f"case {k + 1}")
    text = stream.getvalue()
    assert text.count("\r\x1b[2K") == 4 and text.count("\n") == 1 and text.endswith("case 4\n")
    assert "sweep [#######---------------------] 1/4 " in text


def test_disabled_writes_nothing() -> None:
    stream = _Terminal()
    progress = Progress(2, "x", stream=stream, enabled=False)
    progress.advance(count=2)
    assert stream.getvalue() == "" and progress.done == 2
