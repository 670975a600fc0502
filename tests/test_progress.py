"""Progress of counted work: short logs off a terminal, one redrawn bar on it."""

import io

from wiimocapd.commands._common import progress_printer


class FakeClock:
    def __init__(self) -> None:
        self.t = 0.0

    def __call__(self) -> float:
        return self.t


def test_off_a_terminal_progress_is_throttled_to_a_line_every_interval():
    out, clock = io.StringIO(), FakeClock()
    report = progress_printer("database", out, interval_s=10.0, clock=clock)
    for i in range(10_000):
        clock.t = i * 0.01  # 100 s in all
        report(i, 10_000, f"clip{i}.bvh")
    report(10_000, 10_000, "done")
    lines = out.getvalue().splitlines()
    assert lines[0].startswith("database [") and "1/10000 clip0.bvh" in lines[0]
    assert lines[-1] == "database: 10000/10000 done in 100.0 s"
    assert 10 <= len(lines) <= 12  # not 10,000


def test_on_a_terminal_the_bar_is_redrawn_in_place():
    class Tty(io.StringIO):
        def isatty(self) -> bool:
            return True

    out, clock = Tty(), FakeClock()
    report = progress_printer("train", out, clock=clock)
    for i in range(5):
        clock.t = float(i)
        report(i, 5, "net")
    report(5, 5, "done")
    text = out.getvalue()
    assert text.count("\r\x1b[K") == 6 and text.count("\n") == 1
    assert "[####################] 5/5" in text and text.endswith("done in 4.0 s\n")
