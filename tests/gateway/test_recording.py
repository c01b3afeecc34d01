"""The gateway's recording: durable, numbered, bounded, readable by seq; a crash never leaves half a record."""

from __future__ import annotations

import json
import os
import signal
import sqlite3
import subprocess
import sys
import textwrap
import time

import pytest

from rehap_gateway.api.models import JobTransitionEvent, parse_record
from rehap_gateway.recording import Recorder, RecordingError, Retention

from test_zenoh_helpers import make_progress, make_state


def test_records_are_stamped_with_consecutive_seqs_and_the_device_id(tmp_path) -> None:
    with Recorder(tmp_path / "r.db", device_id="rig-1") as rec:
        stamped = [rec.record(make_state(i))[0] for i in range(5)]
        assert [s.seq for s in stamped] == [1, 2, 3, 4, 5]
        assert {s.device_id for s in stamped} == {"rig-1"}
        page = rec.read(0)
        assert [parse_record(p).seq for p in page.payloads] == [1, 2, 3, 4, 5]


def test_the_published_json_is_exactly_what_is_stored(tmp_path) -> None:
    with Recorder(tmp_path / "r.db", device_id="rig-1") as rec:
        _, payload = rec.record(make_state(3))
        assert rec.read(0).payloads == [payload.decode()]


def test_a_reader_sees_records_not_yet_committed(tmp_path) -> None:
    with Recorder(tmp_path / "r.db", device_id="rig-1", flush_interval_s=60, background_flush=False) as rec:
        rec.record(make_state(1))
        assert [parse_record(p).seq for p in rec.read(0).payloads] == [1]


def test_records_survive_a_restart_and_numbering_continues(tmp_path) -> None:
    with Recorder(tmp_path / "r.db", device_id="rig-1") as rec:
        for i in range(10):
            rec.record(make_state(i))
    with Recorder(tmp_path / "r.db", device_id="rig-1") as rec:
        assert rec.last_seq == 10
        assert rec.record(make_state(0))[0].seq == 11
        assert rec.count() == 11


def test_a_recording_of_another_device_is_refused(tmp_path) -> None:
    Recorder(tmp_path / "r.db", device_id="rig-1").close()
    with pytest.raises(RecordingError, match="rig-1"):
        Recorder(tmp_path / "r.db", device_id="rig-2")


def test_read_filters_by_range_topic_and_job_and_pages(tmp_path) -> None:
    with Recorder(tmp_path / "r.db", device_id="d") as rec:
        for i in range(20):
            rec.record(make_state(i, job_id="j1" if i >= 10 else None))
        rec.record(make_progress(1, 2, job_id="j1"))
        seqs = lambda page: [parse_record(p).seq for p in page.payloads]  # noqa: E731
        assert seqs(rec.read(5, until_seq=8)) == [6, 7, 8]
        assert seqs(rec.read(0, topics=["job"])) == [21]
        assert seqs(rec.read(0, job_id="j1")) == list(range(11, 22))
        page = rec.read(0, limit=4)
        assert seqs(page) == [1, 2, 3, 4] and page.more and page.first_seq == 1 and page.last_seq == 21
        assert not rec.read(17, limit=4).more


def test_runs_are_indexed_with_their_span_and_final_state(tmp_path) -> None:
    with Recorder(tmp_path / "r.db", device_id="d") as rec:
        rec.record(make_state(0))
        rec.record(JobTransitionEvent(job_id="j1", previous="queued", current="running"))
        for i in range(5):
            rec.record(make_state(i, job_id="j1"))
        rec.flush()
        rec.record(JobTransitionEvent(job_id="j1", previous="running", current="completed"))
        run = rec.runs()[0]
        assert (run.job_id, run.first_seq, run.last_seq, run.state) == ("j1", 2, 8, "completed")
        assert run.ended_s is not None and run.ended_s >= run.started_s


def test_retention_keeps_the_newest_records_and_never_renumbers(tmp_path) -> None:
    retention = Retention(max_records=10, max_age_s=1e9, prune_every_s=1e9)
    with Recorder(tmp_path / "r.db", device_id="d", retention=retention) as rec:
        for i in range(25):
            rec.record(make_state(i))
        assert rec.prune() == 15
        page = rec.read(0)
        assert [parse_record(p).seq for p in page.payloads] == list(range(16, 26)) and page.first_seq == 16


def test_retention_by_age_drops_old_records_and_numbering_survives_an_empty_table(tmp_path) -> None:
    with Recorder(tmp_path / "r.db", device_id="d", retention=Retention(max_age_s=60, prune_every_s=1e9)) as rec:
        old = make_state(1)
        old.gateway_time_s = time.time() - 3600
        rec.record(old)
        rec.record(make_state(2))
        assert rec.prune() == 1 and rec.count() == 1
    with Recorder(tmp_path / "r.db", device_id="d", retention=Retention(max_records=0, prune_every_s=1e9)) as rec:
        rec.prune()
        assert rec.count() == 0
    with Recorder(tmp_path / "r.db", device_id="d") as rec:
        assert rec.record(make_state(3))[0].seq == 3


def test_the_database_is_in_wal_mode(tmp_path) -> None:
    Recorder(tmp_path / "r.db", device_id="d").close()
    with sqlite3.connect(tmp_path / "r.db") as db:
        assert db.execute("PRAGMA journal_mode").fetchone()[0] == "wal"


def _on_disk(db_path) -> list[int]:
    """The seqs committed, as another process would see them (not the recorder's own reads, which flush)."""
    with sqlite3.connect(db_path) as db:
        return [row[0] for row in db.execute("SELECT seq FROM records ORDER BY seq")]


def test_an_event_is_committed_at_once_with_everything_before_it_and_state_waits_for_the_interval(tmp_path) -> None:
    with Recorder(tmp_path / "r.db", device_id="d", flush_interval_s=60) as rec:
        for i in range(3):
            rec.record(make_state(i))
        rec.record(make_progress(1, 10))
        time.sleep(0.3)
        assert _on_disk(tmp_path / "r.db") == [], "state and progress wait for the interval (60 s here)"
        rec.record(JobTransitionEvent(job_id="j1", previous="running", current="failed"))
        deadline = time.monotonic() + 5.0
        while _on_disk(tmp_path / "r.db") != [1, 2, 3, 4, 5] and time.monotonic() < deadline:
            time.sleep(0.01)
        assert _on_disk(tmp_path / "r.db") == [1, 2, 3, 4, 5]


_WRITER = textwrap.dedent(
    """
    import sys, time
    sys.path.insert(0, {tests!r})
    from rehap_gateway.recording import Recorder
    from test_zenoh_helpers import make_state
    rec = Recorder({db!r}, device_id="d", flush_interval_s=0.005, flush_records=7)
    print("ready", flush=True)
    i = 0
    while True:
        stamped, _ = rec.record(make_state(i)); i += 1
        print(stamped.seq, flush=True)  # "published": a subscriber may have it
        if i % 50 == 0:
            time.sleep(0.001)
    """
)


def test_a_gateway_killed_mid_write_leaves_whole_records_with_no_hole(tmp_path) -> None:
    db = tmp_path / "r.db"
    writer = subprocess.Popen(
        [sys.executable, "-c", _WRITER.format(tests=os.path.dirname(__file__), db=str(db))],
        stdout=subprocess.PIPE, text=True,
    )
    try:
        assert writer.stdout.readline().strip() == "ready"
        time.sleep(0.8)
        writer.send_signal(signal.SIGKILL)
        published = [int(line) for line in writer.stdout.read().split()]
        writer.wait(10)
    finally:
        if writer.poll() is None:
            writer.kill()
    with sqlite3.connect(db) as conn:
        assert conn.execute("PRAGMA integrity_check").fetchone()[0] == "ok"
        rows = conn.execute("SELECT seq, payload FROM records ORDER BY seq").fetchall()
    assert len(rows) > 100
    assert [r[0] for r in rows] == list(range(1, len(rows) + 1))
    for seq, payload in rows:
        assert json.loads(payload)["seq"] == seq
    # seqs published but lost with the last batch are never given to other messages
    assert len(published) > 100  # (its last stamps may be on disk unprinted, or printed and lost with their batch)
    with Recorder(db, device_id="d") as rec:  # and it opens again, numbering on after them
        first = rec.record(make_state(0))[0].seq
    assert max(published) < first <= len(rows) + rec.reserve_seqs + 1


def test_a_clean_restart_numbers_on_without_a_hole_and_a_lagging_flusher_never_hands_out_an_unreserved_seq(tmp_path) -> None:
    with Recorder(tmp_path / "r.db", device_id="d", reserve_seqs=3, background_flush=False) as rec:
        seqs = [rec.record(make_state(i))[0].seq for i in range(10)]  # no flush: each 3 need a reservation
        with sqlite3.connect(tmp_path / "r.db") as db:
            reserved = int(db.execute("SELECT value FROM meta WHERE key = 'seq_reserved'").fetchone()[0])
        assert seqs == list(range(1, 11)) and reserved >= 10
    with Recorder(tmp_path / "r.db", device_id="d") as rec:
        assert rec.record(make_state(0))[0].seq == 11


def test_every_commit_leaves_the_reservation_ahead_of_every_seq_handed_out_renewing_it_only_when_half_used(tmp_path) -> None:
    renewals = 0
    with Recorder(tmp_path / "r.db", device_id="d", reserve_seqs=40, background_flush=False) as rec:
        with sqlite3.connect(tmp_path / "r.db") as db:
            previous = None
            for batch in range(30):
                last = [rec.record(make_state(i))[0].seq for i in range(7)][-1]
                rec.flush()
                reserved = int(db.execute("SELECT value FROM meta WHERE key = 'seq_reserved'").fetchone()[0])
                assert reserved >= last, (batch, reserved, last)
                renewals += reserved != previous
                previous = reserved
    assert 4 <= renewals <= 12, f"210 seqs, 40 reserved at a time, renewed at half: {renewals} reservations"


def test_a_closed_recorder_refuses_more_records(tmp_path) -> None:
    rec = Recorder(tmp_path / "r.db", device_id="d")
    rec.close()
    with pytest.raises(RecordingError, match="closed"):
        rec.record(make_state(0))


def test_a_message_is_recorded_once_only(tmp_path) -> None:
    with Recorder(tmp_path / "r.db", device_id="d") as rec:
        state, _ = rec.record(make_state(1))
        with pytest.raises(RecordingError, match="already recorded"):
            rec.record(state)
        assert rec.count() == 1
