"""The garbage collector paced by a stream (pvtol_mav/link/collector.py): the young generation collected right
after a message once near due, survivors frozen, everything handed back when the last stream ends; automatic
collection never turned off."""

from __future__ import annotations

import gc
from collections.abc import Iterator

import pytest

from pvtol_mav.link import collector
from pvtol_mav.link.collector import EARLY, FREEZE_EVERY, Collector


@pytest.fixture(autouse=True)
def _collector_restored(monkeypatch: pytest.MonkeyPatch) -> Iterator[None]:
    was, threshold = gc.isenabled(), gc.get_threshold()
    monkeypatch.setattr(collector, "_streams", 0)  # no stream of another test's in this process
    gc.enable()
    gc.unfreeze()
    yield
    gc.unfreeze()
    gc.set_threshold(*threshold)
    if not was:
        gc.disable()


class _Cycle:
    def __init__(self) -> None:
        self.me = self


def test_a_stream_freezes_what_was_alive_and_its_end_hands_it_back_collection_staying_on() -> None:
    c = Collector()
    c.after_send()
    assert c.engaged and gc.isenabled() and gc.get_freeze_count() > 0
    c.release()
    assert not c.engaged and gc.isenabled() and gc.get_freeze_count() == 0
    c.release()  # twice: nothing more
    assert gc.get_freeze_count() == 0


def test_the_young_generation_is_collected_after_a_message_once_near_due_and_only_then() -> None:
    gc.set_threshold(100, 10, 10)
    c = Collector()
    c.after_send()  # engages: the freeze left the young generation empty, nothing is due
    assert c.collections == 0
    few = [_Cycle() for _ in range(10)]
    c.after_send()
    assert c.collections == 0  # 10 allocations: far from the threshold, nothing collected
    for _ in range(int(EARLY * 100) + 10):
        _Cycle()  # cyclic garbage: only a collection frees it
    assert EARLY * 100 <= gc.get_count()[0] < 100
    c.after_send()
    assert c.collections == 1 and gc.get_count()[0] < EARLY * 100
    c.release()
    del few


def test_an_application_that_turned_collection_off_is_left_so() -> None:
    gc.disable()
    gc.set_threshold(20, 10, 10)
    c = Collector()
    c.after_send()
    for _ in range(100):
        _Cycle()
    c.after_send()
    assert c.collections == 0 and not gc.isenabled()
    c.release()
    assert not gc.isenabled()


def test_what_survives_is_frozen_every_few_collections_and_handed_back_at_the_end() -> None:
    gc.set_threshold(40, 10, 10)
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


def test_two_streams_at_once_share_the_frozen_objects_and_the_last_to_end_hands_them_back() -> None:
    a, b = Collector(), Collector()
    a.after_send()
    b.after_send()
    a.release()
    assert gc.get_freeze_count() > 0  # the second still streams
    b.release()
    assert gc.get_freeze_count() == 0
