"""The client's gap-free feed: a late joiner gets the earlier part by backfill, no gap, no duplicate."""

from __future__ import annotations

import threading
import time

from rehap_gateway.api.client import GatewayClient
from rehap_gateway.recording import Retention

from test_zenoh_helpers import DEVICE, Rig, make_progress, make_state, rig, wait_for, wait_subscribed  # noqa: F401


class Collector:
    def __init__(self) -> None:
        self.records: list = []
        self.live: list[bool] = []
        self.lock = threading.Lock()

    def __call__(self, record, live: bool) -> None:
        with self.lock:
            self.records.append(record)
            self.live.append(live)

    def seqs(self) -> list[int]:
        with self.lock:
            return [r.seq for r in self.records]


def _publish_run(rig: Rig, start: int, stop: int, total: int = 200, job_id: str = "job-1", period_s: float = 0.0) -> None:
    for i in range(start, stop):
        rig.emit(make_state(i, job_id=job_id))
        if i % 10 == 0:
            rig.emit(make_progress(i, total, job_id=job_id))
        if period_s:
            time.sleep(period_s)


def test_a_monitor_joining_mid_run_gets_the_earlier_part_with_no_gap(rig: Rig) -> None:
    rig.emit(make_state(0))  # before the job: not part of the run's backfill
    _publish_run(rig, 0, 100)
    first_job_seq = 2
    client = GatewayClient(rig.client_session(), DEVICE)
    got = Collector()
    follower = client.follow(got, from_job_start=True)
    wait_subscribed(rig)
    publisher = threading.Thread(target=_publish_run, args=(rig, 100, 200), kwargs={"period_s": 0.002})
    publisher.start()
    publisher.join()
    last = rig.recorder.last_seq
    assert wait_for(lambda: got.seqs()[-1:] == [last])
    follower.close()
    assert got.seqs() == list(range(first_job_seq, last + 1))
    assert follower.backfilled > 0 and follower.gaps == []
    assert got.live[0] is False and got.live[-1] is True
    # the backfilled and the live parts meet exactly
    switch = got.live.index(True)
    assert got.seqs()[switch] == got.seqs()[switch - 1] + 1


def test_follow_after_a_seq_backfills_from_there(rig: Rig) -> None:
    _publish_run(rig, 0, 30)
    client = GatewayClient(rig.client_session(), DEVICE)
    got = Collector()
    follower = client.follow(got, after_seq=5)
    wait_subscribed(rig)
    _publish_run(rig, 30, 40)
    last = rig.recorder.last_seq
    assert wait_for(lambda: got.seqs()[-1:] == [last])
    follower.close()
    assert got.seqs() == list(range(6, last + 1))


def test_a_record_lost_on_the_live_stream_is_refilled_from_history(rig: Rig) -> None:
    client = GatewayClient(rig.client_session(), DEVICE)
    got = Collector()
    follower = client.follow(got)
    wait_subscribed(rig)
    rig.emit(make_state(1))
    assert wait_for(lambda: got.seqs() == [1])
    rig.loop.call(rig.recorder.record, make_state(2))  # recorded but never put on Zenoh: "lost"
    rig.emit(make_state(3))
    assert wait_for(lambda: got.seqs() == [1, 2, 3])
    follower.close()
    assert follower.refilled == 1 and follower.gaps == []


def test_what_retention_already_pruned_is_reported_as_a_gap_not_hidden(tmp_path) -> None:
    rig = Rig(tmp_path)
    try:
        rig.recorder.retention = Retention(max_records=10, max_age_s=1e9, prune_every_s=0.0)
        _publish_run(rig, 0, 50)
        rig.recorder.prune()
        client = GatewayClient(rig.client_session(), DEVICE)
        got = Collector()
        gaps: list[tuple[int, int]] = []
        follower = client.follow(got, after_seq=0, on_gap=lambda a, b: gaps.append((a, b)))
        wait_subscribed(rig)
        rig.emit(make_state(99))
        last = rig.recorder.last_seq
        assert wait_for(lambda: got.seqs()[-1:] == [last])
        follower.close()
        first_kept = got.seqs()[0]
        assert gaps == [(1, first_kept - 1)]
        assert got.seqs() == list(range(first_kept, last + 1))
    finally:
        rig.close()


def test_a_silent_live_stream_is_caught_up_from_history(rig: Rig) -> None:
    """Records the gateway recorded but whose publications never arrived, with no later record to
    show the hole (the stream fell silent while the gateway stayed present): follow() asks history."""
    client = GatewayClient(rig.client_session(), DEVICE)
    got = Collector()
    follower = client.follow(got, silence_s=0.5)
    wait_subscribed(rig)
    rig.emit(make_state(1))
    assert wait_for(lambda: got.seqs() == [1])
    for i in range(2, 6):
        rig.loop.call(rig.recorder.record, make_state(i))  # recorded, never put on Zenoh
    assert wait_for(lambda: got.seqs() == [1, 2, 3, 4, 5], timeout_s=15.0)
    follower.close()
    assert follower.silences >= 1 and follower.gaps == [] and got.live == [True, False, False, False, False]
