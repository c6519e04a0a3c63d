"""The progress line's estimates come from the rate measured in the run, and an up-front plan that
the run contradicts is corrected by one line (issue 46, part 4)."""

import io

from graspme_bench.progress import RECHECK_AFTER_S, Progress


class Clock:
    def __init__(self):
        self.t = 0.0

    def __call__(self):
        return self.t


def _run(planned_rate, seconds_each, total=100, steps=40):
    clock, out = Clock(), io.StringIO()
    bar = Progress(total, "part/test", stream=out, planned_rate=planned_rate, clock=clock)
    for _ in range(steps):
        clock.t += seconds_each
        bar.update()
    return out.getvalue()


def test_a_run_slower_than_planned_says_the_time_left_at_its_own_rate():
    text = _run(planned_rate=9.4, seconds_each=1.0)  # 1 scene/s measured
    notes = [line for line in text.splitlines() if "planned" in line]
    assert len(notes) == 1, text  # once, not with every progress line
    assert "measured 1.00 scenes/s" in notes[0] and "9.40 planned" in notes[0]
    # said at the first update past the check time: 80 of 100 scenes left at 1 scene/s
    done = int(RECHECK_AFTER_S)
    assert f"about {(100 - done) // 60}m{(100 - done) % 60:02d}s left" in notes[0], notes[0]


def test_a_run_faster_than_planned_is_said_too_and_one_on_plan_is_not():
    assert "planned" in _run(planned_rate=0.2, seconds_each=1.0)
    assert "planned" not in _run(planned_rate=1.2, seconds_each=1.0)  # within the factor
    assert "planned" not in _run(planned_rate=None, seconds_each=1.0)


def test_the_progress_line_shows_the_measured_rate_and_time_left():
    clock, out = Clock(), io.StringIO()
    bar = Progress(10, "x", stream=out, clock=clock)
    clock.t = 11.0  # past the 10 s between lines on a pipe
    bar.update(2)
    assert "2/10 scenes  0.18 scenes/s  left 0m44s" in out.getvalue()
