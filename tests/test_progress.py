"""StderrProgress: no timer for an infinite delay, nothing pending or scheduled once closed."""

from __future__ import annotations

import io

from flatdisc.io.progress import StderrProgress


def test_infinite_delay_starts_no_timer():
    out = io.StringIO()
    say = StderrProgress("compare", delay=float("inf"), stream=out)
    say("a stage")
    assert say._timer is None  # threading.Timer(inf) would die with OverflowError in its thread
    say.close()
    assert out.getvalue() == ""


def test_closed_by_with_drops_the_pending_line():
    out = io.StringIO()
    with StderrProgress("analyze", delay=3600.0, stream=out) as say:
        say("a quick stage")
        timer = say._timer
        assert timer is not None and say._pending == "a quick stage"
    timer.join(timeout=5)
    assert not timer.is_alive() and say._pending is None and out.getvalue() == ""


def test_shown_at_once_after_the_delay():
    out = io.StringIO()
    say = StderrProgress("derive", delay=0.0, stream=out)
    say("stage one")
    say.close()
    assert out.getvalue().startswith("derive [") and out.getvalue().endswith("] stage one\n")
