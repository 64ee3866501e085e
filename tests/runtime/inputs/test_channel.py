"""The one stop-aware queue between two threads."""
import threading

import pytest

from dmn_runtime.inputs.channel import Channel


def test_items_come_out_in_order_up_to_the_end():
    channel = Channel(3)
    assert [channel.put(item) for item in "abc"] == [True] * 3
    channel.end()
    assert list(channel.items()) == ["a", "b", "c"]
    assert channel.get() == (False, None)


def test_a_full_channel_makes_put_wait_until_an_item_is_taken():
    channel, taken = Channel(1), threading.Event()
    channel.put("a")
    putter = threading.Thread(target=lambda: taken.set() if channel.put("b") else None)
    putter.start()
    assert channel.get() == (True, "a")
    putter.join(timeout=20)
    assert taken.is_set() and channel.get() == (True, "b")


def test_a_stop_ends_a_put_waiting_for_room_and_a_get_waiting_for_an_item():
    channel, stop, results = Channel(1), threading.Event(), []
    channel.put("a")
    putter = threading.Thread(target=lambda: results.append(channel.put("b", stop.is_set)))
    putter.start()
    stop.set()
    putter.join(timeout=20)
    assert results == [False]
    assert Channel(1).get(stop.is_set) == (False, None)
    assert list(channel.items(stop.is_set)) == []


def test_latest_keeps_only_the_newest_item_and_counts_the_ones_it_supersedes():
    channel = Channel(1, latest=True)
    for item in range(4):
        assert channel.put(item)
    assert (channel.get(), channel.dropped) == ((True, 3), 3)
    channel.put(4)
    assert (channel.clear(), channel.dropped) == (1, 3)


def test_a_get_that_waits_past_its_timeout_raises_timeout_error():
    with pytest.raises(TimeoutError):
        Channel(1).get(timeout=0.01)
