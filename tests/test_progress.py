"""The headless progress line keeps moving while a first step (a compile) blocks the frames."""

import io
import time

from viewer.progress import Progress

WAIT = 30.0  # s: generous deadlines for the reporting thread on a loaded machine (no timing is asserted)


def _wait_until(condition) -> None:
    deadline = time.monotonic() + WAIT
    while not condition() and time.monotonic() < deadline:
        time.sleep(0.002)


def test_the_line_moves_while_the_first_step_blocks_then_counts_frames():
    stream = io.StringIO()

    def frames():
        yield 0  # frame 0 is the initial state; frame 1 waits for the first step
        _wait_until(lambda: stream.getvalue().count("\n") >= 3)
        seen_during_first_step.extend(stream.getvalue().splitlines())
        yield 1
        yield 2
        _wait_until(lambda: "frame 3/3" in stream.getvalue())

    seen_during_first_step: list[str] = []
    with Progress("viewer: test", 3, stream=stream, interval=0.005) as progress:
        assert list(progress.count(frames())) == [0, 1, 2]
    assert len(seen_during_first_step) >= 3
    assert all("viewer: test: first physics step" in line for line in seen_during_first_step)
    assert "viewer: test: frame 3/3" in stream.getvalue()
    assert "\r" not in stream.getvalue()  # not a terminal: whole lines, for logs


class _Terminal(io.StringIO):
    def isatty(self) -> bool:
        return True


def test_on_a_terminal_one_line_is_rewritten_and_cleared_at_the_end():
    stream = _Terminal()
    with Progress("viewer: test", 2, stream=stream, interval=0.005) as progress:
        for _ in progress.count(range(2)):
            _wait_until(lambda: stream.getvalue().count("\r") >= 2)
    text = stream.getvalue()
    assert "\n" not in text and text.count("\r") >= 3
    assert text.endswith("\r\033[K")  # the line is erased, so the next message starts clean
