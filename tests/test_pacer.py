"""The real-time pacer of the stepping loop (cosim/core/pacer.py) on a fake clock: one sleep
per frame then a bounded spin, lateness and overruns accounted on the frame."""
import pytest

from fake_clock import FakeClock
from cosim.core import pacer as pacer_module


def paced(monkeypatch, frame, works, oversleep=5e-5):
    clock = FakeClock(oversleep=oversleep)
    monkeypatch.setattr(pacer_module, "_time", clock)
    overruns = []
    pacer = pacer_module.Pacer(frame, len(works) - 1,
                                 lambda k, t, over, f: overruns.append((k, over)))
    start = pacer.start()
    spins = []
    for k, w in enumerate(works):
        before_sleeps, before = len(clock.sleeps), clock.readings
        pacer.wait(k)
        spins.append((len(clock.sleeps) - before_sleeps, clock.readings - before))
        clock.work(w)
        pacer.done(k, k * frame)
    pacer.stop()
    return pacer, clock, start, spins, overruns


def test_the_pacer_sleeps_once_per_frame_then_spins_at_most_its_spin_time(monkeypatch):
    pacer, clock, start, spins, overruns = paced(monkeypatch, 1e-3, [1e-4] * 20)
    assert pacer.spin == pacer_module.Pacer.SPIN_S
    assert len(clock.sleeps) == 20 and all(s == 1 for s, _ in spins)
    # after the sleep (which overslept by 50 us) the spin reads the clock until the frame
    # starts: at most (spin - oversleep) / tick readings, never more
    limit = (pacer.spin - clock.oversleep) / clock.tick + 5
    assert all(r <= limit for _, r in spins), spins
    assert max(r for _, r in spins) > 200          # it did spin (250 readings of 1 us)
    # each point starts on its frame, as late as one clock reading at most
    assert pacer.late.max() <= 2 * clock.tick and pacer.late.min() >= 0.0
    assert pacer.overruns == 0 and overruns == []
    assert clock.now >= start + 19 * 1e-3             # paced: 20 points take 19 frames


def test_the_spin_never_takes_more_than_a_third_of_a_short_frame(monkeypatch):
    # real-time factor 10: 0.1 ms frames, shorter than SPIN_S (0.3 ms)
    pacer, clock, _, spins, _ = paced(monkeypatch, 1e-4, [1e-5] * 50, oversleep=0.0)
    assert pacer.spin == pytest.approx(1e-4 / 3)
    assert all(s == 1 for s, _ in spins[1:])
    assert all(r <= pacer.spin / clock.tick + 3 for _, r in spins), spins


def test_lateness_and_overruns_are_accounted_on_the_frame(monkeypatch):
    works = [1e-4] * 10
    works[3] = 2.5e-3                 # point 3's exchange and doStep take 2.5 frames
    pacer, clock, start, spins, overruns = paced(monkeypatch, 1e-3, works)
    assert [k for k, _ in overruns] == [3, 4]      # 3 ends 1.5 frames late; 4 starts late
    assert overruns[0][1] == pytest.approx(1.5e-3, abs=1e-5)
    assert pacer.overruns == 2
    # point 4 starts at 3 + 2.5 frames = 1.5 frames late, without sleeping or spinning
    assert pacer.late[4] == pytest.approx(1.5e-3, abs=1e-5) and spins[4] == (0, 3)
    assert pacer.late[5] == pytest.approx(0.6e-3, abs=1e-5)   # 4 ended at 5.6 frames
    # 5 ended 0.3 ms before frame 6: no sleep, a spin of at most SPIN_S, on time again
    assert spins[6][0] == 0 and spins[6][1] <= pacer.spin / clock.tick + 5
    assert pacer.late[6] <= 2 * clock.tick and spins[7][0] == 1
    assert pacer.late[9] <= 2 * clock.tick
