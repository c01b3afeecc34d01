"""``rehap/<id>/states``: the state payloads batched, byte for byte as
published on ``state``, in order, flushed before any other publication and
by the server's timer when the stream stops; nothing batched while nobody
subscribes."""

from __future__ import annotations

import json
import threading

from rehap_gateway.api.state_batch import MAX_STATES, PERIOD_S, StateBatcher, split_states

from test_zenoh_helpers import DEVICE, Rig, make_progress, make_state, rig, wait_for, wait_subscribed  # noqa: F401


class _Clock:
    def __init__(self) -> None:
        self.now = 100.0

    def __call__(self) -> float:
        return self.now


def test_a_batch_goes_at_ten_states_or_when_its_oldest_is_a_period_old():
    clock = _Clock()
    batcher = StateBatcher(clock)
    payloads = [json.dumps({"seq": i, "topic": "state", "text": "a\nb"}).encode() for i in range(MAX_STATES)]
    assert all(batcher.add(p) is None for p in payloads[:-1])
    batch = batcher.add(payloads[-1])
    assert split_states(batch) == payloads  # each payload back byte for byte (escaped newlines stay escaped)
    assert batcher.take() is None
    batcher.add(b'{"seq":11}')
    started = clock.now
    clock.now = started + PERIOD_S / 2
    assert batcher.take_stale() is None
    clock.now = started + PERIOD_S * 1.001
    assert batcher.add(b'{"seq":12}') == b'{"seq":11}\n{"seq":12}'  # the oldest is a period old
    batcher.add(b'{"seq":13}')
    clock.now += PERIOD_S * 1.001
    assert batcher.take_stale() == b'{"seq":13}'
    assert batcher.take_stale() is None and batcher.take() is None


def _states_subscriber(rig: Rig):
    batches: list[bytes] = []
    plain: list[bytes] = []
    lock = threading.Lock()
    session = rig.client_session()

    def on(into):
        def callback(sample):
            with lock:
                into.append(sample.payload.to_bytes())
        return callback

    subscribers = [session.declare_subscriber(f"rehap/{DEVICE}/states", on(batches)),
                   session.declare_subscriber(f"rehap/{DEVICE}/state", on(plain))]
    wait_subscribed(rig, "states", "state")
    return batches, plain, subscribers


def test_states_carry_every_state_payload_as_published_in_order_and_go_before_other_publications(rig: Rig):
    batches, plain, _ = _states_subscriber(rig)
    for i in range(25):
        rig.emit(make_state(i))
    rig.emit(make_progress(1, 10))  # seq 26: the 5 states before it are sent first
    assert wait_for(lambda: len(plain) == 25 and sum(len(split_states(b)) for b in batches) == 25)
    assert [len(split_states(b)) for b in batches] == [10, 10, 5]
    assert [p for b in batches for p in split_states(b)] == plain  # exactly what `state` carried
    assert [json.loads(p)["seq"] for p in plain] == list(range(1, 26))


def test_a_stream_that_stops_leaves_no_state_behind(rig: Rig):
    batches, plain, _ = _states_subscriber(rig)
    for i in range(3):
        rig.emit(make_state(i))
    # nothing else is published: the server's timer sends them within ~2 periods
    assert wait_for(lambda: sum(len(split_states(b)) for b in batches) == 3, timeout_s=5)
    assert [p for b in batches for p in split_states(b)] == plain


def test_nothing_is_batched_while_nobody_subscribes_to_states(rig: Rig):
    batches, plain, subscribers = _states_subscriber(rig)
    subscribers[0].undeclare()
    assert wait_for(lambda: not rig.server._states.matching_status.matching)
    assert wait_for(lambda: not rig.server._states_wanted)
    for i in range(12):
        rig.emit(make_state(i))
    assert wait_for(lambda: len(plain) == 12)
    assert rig.server._batcher.take() is None  # nothing was queued
    assert batches == []
