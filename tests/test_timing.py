"""tinav.timing: each section gets its own time (nested sections excluded), only while recording."""

from __future__ import annotations

import pytest

from tinav import timing


class Clock:
    def __init__(self):
        self.t = 0.0

    def __call__(self) -> float:
        return self.t


def test_nested_sections_count_their_own_time_and_add_up_to_the_total(monkeypatch):
    clock = Clock()
    monkeypatch.setattr(timing.time, "perf_counter", clock)
    with timing.record() as totals:
        clock.t += 1.0  # outside any section: only in the total
        with timing.section("outer"):
            clock.t += 2.0
            with timing.section("inner"):
                clock.t += 3.0
            clock.t += 0.5
        with timing.section("inner"):
            clock.t += 4.0
    assert totals == {"outer": 2.5, "inner": 7.0, "total": 10.5}


def test_sections_cost_nothing_and_record_nothing_outside_a_recording(monkeypatch):
    calls = []
    monkeypatch.setattr(timing.time, "perf_counter", lambda: calls.append(1) or 0.0)
    with timing.section("env"):
        pass
    assert calls == []
    with pytest.raises(RuntimeError, match="already recording"), timing.record(), timing.record():
        pass
    with timing.record() as totals:  # the failed one left nothing open
        pass
    assert set(totals) == {"total"}
