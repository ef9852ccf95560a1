"""--time-limit's rule (tdil_jax/run/deadline.py), on a fake clock: no training needed."""

from tdil_jax.run.deadline import Deadline


class Clock:
    def __init__(self):
        self.t = 0.0

    def __call__(self):
        return self.t


def units_run(limit, unit_s, first_s, n=100):
    """How many units a loop of `n` runs before the deadline stops it."""
    clock = Clock()
    d = Deadline(limit, clock=clock)
    for i in range(n):
        d.start()
        clock.t += first_s if i == 0 else unit_s
        if d.out_of_time():
            return i + 1
        d.done()
    return n


def test_no_limit_never_stops():
    assert units_run(None, 10.0, 10.0) == 100


def test_first_unit_always_runs_and_compile_time_is_not_the_estimate():
    assert units_run(1.0, 10.0, 50.0) == 1          # the first unit alone is past the limit
    # a 50 s compiling first unit then 10 s units: stop where one more 10 s unit would pass 100 s
    assert units_run(100.0, 10.0, 50.0) == 6       # ends at 100 s: a seventh would end at 110 s
    assert units_run(100.0, 10.0, 10.0) == 10


def test_the_next_unit_is_timed_as_the_longest_so_far():
    clock = Clock()
    d = Deadline(100.0, clock=clock)
    for unit_s in (5.0, 40.0, 1.0):                # compile, one slow unit, one fast unit
        d.start()
        clock.t += unit_s
        assert not d.out_of_time()
        d.done()
    d.start()
    clock.t += 1.0                                  # at 47 s: 47 + 40 fits, at 61 s it would not
    assert not d.out_of_time()
    d.done()
    clock.t = 61.0
    d.start()
    assert d.out_of_time()
