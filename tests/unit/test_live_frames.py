"""Which grid rows of an unpaced live run become frames (``traces.live._FrameClock``): at
most the display rate per second of wall-clock time, however fast or slow the run, on a
clock the test sets."""
import numpy as np

from traces.live import _FrameClock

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
