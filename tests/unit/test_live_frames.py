"""Which grid rows of an unpaced live run become frames (``traces.live._FrameClock``): at
most the display rate per second of wall-clock time, however fast or slow the run, on a
clock the test sets."""
import numpy as np
import pytest

from traces.live import _FrameClock
from traces.scene import every_steps

RATE_HZ = 60.0


def frames_of(chunks_s, rows=6):
    """The frames of chunks of ``rows`` grid rows arriving at wall times ``chunks_s`` [s]
    of a stream opened at 0 s: one bool mask per chunk."""
    now = iter([0.0, *chunks_s])
    clock = _FrameClock(RATE_HZ, clock=lambda: next(now))
    return [clock.frames(rows) for _ in chunks_s]


def test_a_run_faster_than_the_display_sends_at_the_display_rate():
    """A chunk every 1 ms (a 100x real-time run at 0.1 s chunks): over 2 s of wall time,
    the first row, then one frame per display instant, each the newest row."""
    masks = frames_of(np.arange(1, 2001) * 1e-3)
    sent = sum(int(m.sum()) for m in masks)
    assert 2 * RATE_HZ <= sent <= 2 * RATE_HZ + 2, sent
    assert masks[0][0] and all(m.sum() <= 1 for m in masks[1:])
    assert all(m[-1] for m in masks[1:] if m.any())


def test_a_run_slower_than_the_display_sends_every_row():
    masks = frames_of(np.arange(1, 21) * 0.2)  # 6 rows at 60 Hz take 0.1 s of real time
    assert all(m.all() for m in masks)


def test_the_frames_of_a_late_chunk_are_spread_evenly_and_end_at_its_newest_row():
    now = iter([0.0, 0.0, 3.5 / RATE_HZ])  # the next instant was due at 1 / RATE_HZ
    clock = _FrameClock(RATE_HZ, clock=lambda: next(now))
    clock.frames(1)  # the first row, at the opening
    assert np.flatnonzero(clock.frames(12)).tolist() == [3, 7, 11]  # 1 + 2.5 periods late


def test_a_run_that_speeds_up_owes_no_frames_from_its_slow_part():
    slow = list(np.arange(1, 11) * 0.2)  # 2 s slower than the display: every row sent
    fast = list(2.0 + np.arange(1, 1001) * 1e-3)  # then 1 s at 100x
    masks = frames_of(slow + fast)
    assert sum(int(m.sum()) for m in masks[len(slow):]) <= RATE_HZ + 1


def test_a_huge_display_rate_overflows_nothing():
    now = iter([0.0, 1e6])
    clock = _FrameClock(1e308, clock=lambda: next(now))
    assert clock.frames(6).all()


@pytest.mark.parametrize("h", [1e-4, 1e-3, 0.005, 0.01, 0.0333])
@pytest.mark.parametrize("rate_hz", [20.0, 60.0, 80.0, 144.0])
@pytest.mark.parametrize("factor", [0.1, 1.0, 2.5])
def test_a_paced_grid_never_shows_more_than_the_display_rate(h, rate_hz, factor):
    """Paced at ``factor``, frames every N steps come 1 / (N h / factor) times per
    wall-clock second: at most the rate (rounding N down would exceed it, e.g. N = 3 at
    h = 5 ms and 60 Hz: 66.7 frames a second), and a multiple of the trace's every."""
    for trace_every in (1, 3):
        n = every_steps(rate_hz / factor, h, trace_every, at_most=True)
        assert n % trace_every == 0 and factor / (n * h) <= rate_hz * (1 + 1e-9)
        if n > trace_every:  # and no coarser than it must be
            assert factor / ((n - trace_every) * h) > rate_hz * (1 - 1e-9)
