"""The networked controller's exact handling of late, reordered, lost and relabelled data
(hil.core.history, hil.nodes.control_loop; docs/design.md, note 16).

The reference of each test is a bank stepped directly with the data as it really was (the
measurement at its own tick, the input the plant really applied) and the commands the
controller under test really sent: after its re-run, the controller's observer and
detector must be that reference's to round-off.
"""

from __future__ import annotations

import numpy as np
import pytest

from hil.core.history import BankHistory
from hil.net.codec import Kind, Message, slip_flags
from hil.nodes.control_loop import DEGRADED, ControlLoop
from hil.scenario import assemble
from hil.sim.engine import Simulation

TICKS = 400


@pytest.fixture(scope="module")
def trace(sc):
    """Case A's reference run: agent 1's events and its neighbours' yhat, tick by tick."""
    sim = Simulation(sc)
    sim.stepwise = True
    return sim.run(TICKS * sc.dt)


def _meas(sc, seq: int, k: int, y: np.ndarray, flags: int = 0) -> Message:
    return Message(Kind.MEAS, 1, seq, 0, k * sc.dt, np.asarray(y, float), flags)


def _events(trace) -> list[int]:
    return [int(k) for k in np.flatnonzero(trace.event[:, 0])]


def _feed_neighbours(loop: ControlLoop, trace, k: int) -> None:
    for j in loop.neighbours:
        loop.neighbour(j, Message(Kind.YHAT, j + 1, k, 0, k * 1.0, trace.yhat[k, j], 0))


def _run(sc, trace, arrival: dict[int, int], flags: dict[int, int] | None = None):
    """A ControlLoop fed agent 1's events, event e (a tick) at tick arrival.get(e, e);
    returns the loop and the commands it sent by tick."""
    loop = ControlLoop(sc, 0)
    events = _events(trace)
    due: dict[int, list[tuple[int, int]]] = {}
    for seq, e in enumerate(events):
        due.setdefault(arrival.get(e, e), []).append((seq, e))
    sent = {}
    for k in range(TICKS):
        for seq, e in due.get(k, []):
            loop.measurement(_meas(sc, seq, e, trace.y[e, 0], (flags or {}).get(e, 0)))
        _feed_neighbours(loop, trace, k)
        step = loop.step(k)
        if step is not None:
            sent[k] = step.u[0].copy()
    return loop, sent


def _reference(sc, trace, sent: dict[int, np.ndarray], applied: dict[int, int]):
    """A bank stepped with every measurement at its tick, the commands ``sent`` and, at
    each tick j of ``applied``, the observer input of tick applied[j]: its xhat by tick."""
    bank = assemble.controllers(sc, [0], True, 0)
    hist = BankHistory(bank, TICKS + 1)
    ybar, xhat = None, {}
    for k in range(TICKS):
        if trace.event[k, 0]:
            ybar = trace.y[k, 0].copy()
        if ybar is None:
            continue
        defense = bool(bank.law.alarm[0] and bank.law.defense_enabled[0])
        un = sent[k] + (bank.estimator.uahat[0] if defense else 0.0)
        hist.set_ybar(k, k, ybar)
        hist.set_applied(k, applied.get(k, False))
        hist.step(k, un, k)
        xhat[k + 1] = bank.observer.xhat[0].copy()
    return xhat


def _state_of(loop: ControlLoop, k: int) -> np.ndarray:
    """The loop's xhat before its step k (its history's record), or now (k past its last)."""
    x = loop.history.xhat_before(k)
    return loop.bank.observer.xhat[0].copy() if x is None else x


def test_a_late_measurement_re_runs_the_observer_exactly(sc, trace) -> None:
    events = _events(trace)
    late = {e: e + 20 for e in events[2:]}  # 20 ms late (at 1 kHz), every one after the start
    loop, sent = _run(sc, trace, late)
    xhat = _reference(sc, trace, sent, {})
    arrived = [e for e, k in late.items() if k < TICKS]
    assert loop.late_meas == len(arrived) and loop.reruns > 0 and loop.refused == 0
    # every tick up to the last measurement's, which the re-runs made exact: the
    # reference's to round-off (later ones still wait for theirs)
    last = max(arrived)
    for k in range(loop.history.oldest() + 1, last + 1):
        np.testing.assert_allclose(_state_of(loop, k), xhat[k], rtol=1e-9, atol=1e-12)


def test_a_reordered_measurement_is_put_back_at_its_tick(sc, trace) -> None:
    events = _events(trace)
    a, b = events[5], events[6]
    loop, sent = _run(sc, trace, {a: b + 3, b: b + 1})  # b overtakes a
    xhat = _reference(sc, trace, sent, {})
    np.testing.assert_allclose(loop.bank.observer.xhat[0], xhat[TICKS], rtol=1e-9, atol=1e-12)
    np.testing.assert_allclose(_state_of(loop, b + 2), xhat[b + 2], rtol=1e-9, atol=1e-12)
    assert loop.lost == 0 and loop.late_meas == 2


def test_a_slip_is_corrected_with_the_input_the_plant_applied(sc, trace) -> None:
    """The plant's y at tick e says it applied the command of 3 ticks before the one the
    observer assumed (e - 5 instead of e - 2): the re-run uses that tick's observer input."""
    events = _events(trace)
    e = events[8]
    loop, sent = _run(sc, trace, {}, {e: slip_flags(3)})
    assert loop.slips == 1
    xhat = _reference(sc, trace, sent, {e - 1: e - 5})  # tick e - 1's step, e - 5's input
    np.testing.assert_allclose(loop.bank.observer.xhat[0], xhat[TICKS], rtol=1e-9, atol=1e-12)
    # a fail-safe zero is an input the controller knows too
    loop0, _ = _run(sc, trace, {}, {e: slip_flags(None)})
    assert np.all(np.isfinite(loop0.bank.observer.xhat)) and loop0.slips == 1


def test_a_lost_measurement_voids_its_ticks_and_says_degraded(sc, trace) -> None:
    events = _events(trace)
    gone = events[10]
    loop, _ = _run(sc, trace, {gone: 10 * TICKS})  # never arrives within the run
    assert loop.lost == 1
    assert loop.degraded["lost"] > 0 and loop.degraded["any"] >= loop.degraded["lost"]


def test_a_measurement_older_than_the_history_is_refused_and_counted(sc, trace,
                                                                     tmp_path) -> None:
    from hil.scenario import load_scenario

    events = _events(trace)
    path = tmp_path / "short_history.toml"
    path.write_text(sc.text.replace("freshness_s = 1.0", "freshness_s = 0.05"))
    small = load_scenario(path)
    loop, _ = _run(small, trace, {events[4]: events[4] + 300})
    # the command hold (253 ticks at 1 kHz) wins over freshness_s's 50 ticks
    assert loop.horizon == 253 + 3
    assert loop.refused == 1 and loop.degraded["refused"] == 1 and loop.late_meas == 0


def test_the_degraded_reasons_are_status_bits_in_their_order() -> None:
    assert DEGRADED == ("waiting", "refused", "lost", "void")


def test_a_hole_is_asked_for_once_per_round_trip_and_put_back_when_it_comes(sc, trace) -> None:
    events = _events(trace)
    loop = ControlLoop(sc, 0)
    for k in range(12):
        for seq, e in enumerate(events[:12]):
            if e == k and seq != 5:  # seq 5 is lost on the link
                loop.measurement(_meas(sc, seq, e, trace.y[e, 0]))
        _feed_neighbours(loop, trace, k)
        loop.step(k)
        asked = loop.wanted(k)
        assert asked == ([5] if k >= events[6] else []), (k, asked)  # every tick: 1-tick trip
    loop.measurement(_meas(sc, 5, events[5], trace.y[events[5], 0]))  # the copy comes
    loop.measurement(_meas(sc, 5, events[5], trace.y[events[5], 0]))  # and a second one
    assert loop.copies == 1 and loop.late_meas == 1 and loop.contig == 11
    assert loop.wanted(12) == [] and loop.lost == 0


def test_a_nack_names_at_most_its_maximum_and_a_bad_one_is_refused() -> None:
    from hil.nodes.protocol import NACK_MAX, decode_nack, encode_nack

    assert decode_nack(encode_nack([3, 7, 2**40])) == [3, 7, 2**40]
    assert decode_nack(encode_nack(list(range(100)))) == list(range(NACK_MAX))
    for bad in (b"", b"\x01", encode_nack([1])[:-1], b"\xff\xff" + bytes(8)):
        with pytest.raises(ValueError):
            decode_nack(bad)
