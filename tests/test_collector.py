"""The garbage collector paced by a stream (pvtol_mav/link/collector.py): off on its own while the stream runs,
the young generation collected right after a message when due, everything handed back at the end."""

from __future__ import annotations

import gc

import pytest

from pvtol_mav.link.collector import FREEZE_EVERY, Collector


@pytest.fixture(autouse=True)
def _collector_restored() -> None:
    was, threshold = gc.isenabled(), gc.get_threshold()
    yield
    gc.unfreeze()
    gc.set_threshold(*threshold)
    if was:
        gc.enable()


class _Cycle:
    def __init__(self) -> None:
        self.me = self


def test_the_stream_turns_automatic_collection_off_and_the_end_turns_it_back_on() -> None:
    gc.enable()
    c = Collector()
    c.after_send()
    assert c.engaged and not gc.isenabled() and gc.get_freeze_count() > 0
    c.release()
    assert not c.engaged and gc.isenabled() and gc.get_freeze_count() == 0
    c.release()  # twice: nothing more
    assert gc.isenabled()


def test_a_collector_disabled_before_the_stream_stays_disabled_after_it() -> None:
    gc.disable()
    c = Collector()
    c.after_send()
    c.release()
    assert not gc.isenabled()


def test_the_young_generation_is_collected_after_a_message_once_due_and_only_then() -> None:
    gc.set_threshold(50, 10, 10)
    c = Collector()
    c.after_send()  # engages: nothing is due yet (the freeze left the young generation empty)
    assert c.collections == 0
    cycles = [_Cycle() for _ in range(10)]
    del cycles
    c.after_send()
    assert c.collections == 0  # 10 allocations: under the threshold, nothing collected
    for _ in range(100):
        _Cycle()  # cyclic garbage: only a collection frees it
    assert gc.get_count()[0] >= 50
    c.after_send()
    assert c.collections == 1 and gc.get_count()[0] < 50
    c.release()


def test_what_survives_is_frozen_every_few_collections_and_handed_back_at_the_end() -> None:
    gc.set_threshold(20, 10, 10)
    c = Collector()
    c.after_send()
    frozen0 = gc.get_freeze_count()
    kept = []
    for _ in range(FREEZE_EVERY):
        kept.append([_Cycle() for _ in range(30)])  # survivors of each collection
        c.after_send()
    assert c.collections == FREEZE_EVERY
    assert gc.get_freeze_count() >= frozen0 + 30 * FREEZE_EVERY  # the survivors left the generations' scans
    c.release()
    assert gc.get_freeze_count() == 0
    del kept
    assert gc.collect() > 0  # the cycles made while frozen are collected once handed back


def test_two_streams_at_once_share_the_collector_and_the_last_to_end_hands_it_back() -> None:
    gc.enable()
    a, b = Collector(), Collector()
    a.after_send()
    b.after_send()  # engaged while the first has it off: it must not take "off" for the state to restore
    a.release()
    assert not gc.isenabled() and gc.get_freeze_count() > 0  # the second still streams
    b.release()
    assert gc.isenabled() and gc.get_freeze_count() == 0
