"""The serial link without a device: 1200 baud is refused before any port
is opened, bytes flow both ways through a pyserial URL, and the link's
keep-alive is a heartbeat numbered behind the window (a duplicate to the
device, PROTOCOL §5.2) with filler on a noisy line."""

from __future__ import annotations

import asyncio
import dataclasses

import pytest

from conftest import run_async

from rehap_gateway.link import KEEPALIVE_MS, DeviceLink, LinkError, SerialTransport, open_port
from rehap_gateway.protocol import MAX_FRAME_BYTES, SYNC, Ack, FrameDecoder, HostHeartbeat, decode_frame, encode_message_frame


@pytest.mark.parametrize("url", ["/dev/null", "loop://", "socket://127.0.0.1:9"])
def test_1200_baud_is_refused_before_the_port_is_opened(url):
    with pytest.raises(LinkError, match="1200 baud"):
        open_port(url, baudrate=1200)


def test_a_port_that_cannot_be_opened_is_a_link_error():
    with pytest.raises(LinkError, match="cannot open"):
        open_port("/dev/rehap-no-such-port")


def test_bytes_flow_through_a_pyserial_url_and_close_is_reported_once():
    async def main():
        got, closed = bytearray(), []
        transport = await SerialTransport.open("loop://", got.extend, closed.append)
        transport.write(b"\x7e\x06\x00\x01")
        async with asyncio.timeout(2):
            while len(got) < 4:
                await asyncio.sleep(0.005)
        transport.close()
        transport.close()
        await asyncio.sleep(0.05)
        assert bytes(got) == b"\x7e\x06\x00\x01"
        assert closed == ["closed by the gateway"]
        assert not transport.is_open

    run_async(main(), 5)


def test_a_write_after_pyserial_closed_a_socket_port_under_it_reports_the_loss_instead_of_raising():
    """A reconnect racing a stop: pyserial's ``socket://`` handle is None
    once closed, and its write raised TypeError or AttributeError out of the
    connection."""
    import socket

    async def main():
        server = socket.socket()
        server.bind(("127.0.0.1", 0))
        server.listen(1)
        closed = []
        transport = await SerialTransport.open(f"socket://127.0.0.1:{server.getsockname()[1]}", lambda _: None,
                                               closed.append)
        peer, _ = server.accept()
        try:
            # pyserial's close, caught half way by the write (it checked
            # is_open first): the handle is gone, the port still says open.
            sock, transport._port._socket = transport._port._socket, None
            sock.close()
            transport.write(b"\x7e\x06\x00\x01")
            await asyncio.sleep(0.05)
            assert closed and closed[0].startswith("write failed"), closed
            assert not transport.is_open
        finally:
            transport.close()
            peer.close()
            server.close()

    run_async(main(), 5)


class _FakeTransport:
    def __init__(self):
        self.written = bytearray()
        self.is_open = True

    def write(self, data):
        self.written += data


def _open_link(now):
    link = DeviceLink(lambda m, t: None, lambda r: None, clock=lambda: now[0])
    link.transport = _FakeTransport()
    link.sender.start_session(now[0], first_seq=10)
    link.sender.data_to_send()
    # the device answers the identify: the session is open, next seq 11
    link.sender.on_device_frame(11, 0x82, now[0])
    return link


def test_keepalive_is_a_heartbeat_64_behind_the_window_only_after_silence():
    now = [1000]
    link = _open_link(now)
    link._last_tx_ms = now[0]
    link._keep_alive(now[0] + KEEPALIVE_MS - 1)
    assert not link.transport.written
    now[0] += KEEPALIVE_MS
    link._keep_alive(now[0])
    data = bytes(link.transport.written)
    assert data[0] == SYNC
    frames = FrameDecoder().feed(data)
    assert len(frames) == 1 and frames[0].seq == (11 - 64) & 0xFF
    assert isinstance(decode_frame(frames[0]), HostHeartbeat)
    assert link.sender.next_seq == 11 and link.sender.in_flight == 0, "the sender's numbering is untouched"
    assert len(data) < 20, "no filler on a clean line"


def test_keepalive_adds_filler_on_a_noisy_line():
    now = [1000]
    link = _open_link(now)
    link._noisy_until_ms = now[0] + 10_000
    now[0] += KEEPALIVE_MS
    link._keep_alive(now[0])
    data = bytes(link.transport.written)
    assert data.endswith(bytes([SYNC]) * MAX_FRAME_BYTES)
    assert link.counters.padding_bytes == MAX_FRAME_BYTES


def test_a_poll_that_heartbeats_writes_no_keep_alive_beside_it():
    """After 100 ms of silence the sender's heartbeat goes out; the
    keep-alive (for a stalled window only) must not follow it at once."""
    now = [1000]
    link = _open_link(now)
    link._last_tx_ms = now[0]
    now[0] += 100
    link._poll_once(now[0])
    frames = FrameDecoder().feed(bytes(link.transport.written))
    assert [type(decode_frame(f)) for f in frames] == [HostHeartbeat]
    assert frames[0].seq == 11, "the sender's own, in the window"
    assert link.counters.keepalives == 0


def test_each_message_is_delivered_with_what_its_own_frame_acknowledged():
    """A report's queue credits count the commands the device had when it
    sent it: exactly those its frame acknowledges (every device frame's seq
    byte is the device's next expected seq). Acks read after it in the same
    read must not count for it, or the runner over-fills the device's queue
    (queue_full under load, when reads carry several frames)."""
    from test_position import report

    now = [1000]
    seen = []
    link = DeviceLink(lambda m, t: seen.append((m.NAME, link.acked_at_message)), lambda r: None, clock=lambda: now[0])
    link.transport = _FakeTransport()
    link.sender.start_session(now[0], first_seq=10)
    link.sender.data_to_send()
    link.sender.on_device_frame(11, 0x82, now[0])  # identify answered: the device expects 11
    before = link.sender.acknowledged_through
    first, second = (link.submit(HostHeartbeat(host_time_ms=i)) for i in (1, 2))  # seqs 11 and 12
    # one read: a report sent before the device had either, then an ack of both
    link._on_data(encode_message_frame(11, report()) + encode_message_frame(13, Ack()))
    assert seen == [("state_report", before), ("ack", second)], seen
    assert before < first < second == link.sender.acknowledged_through


def _feed_on_another_thread(link, data):
    """Calls the link as its reader thread does (the shortcut is only taken off the loop)."""
    import threading

    failure = []

    def read():
        try:
            link._on_data(data)
        except BaseException as exc:  # noqa: BLE001 - handed to the test
            failure.append(exc)

    thread = threading.Thread(target=read)
    thread.start()
    thread.join(5)
    assert not failure, failure


def _open_link_with_off_loop(now, taken, on_message):
    link = DeviceLink(on_message, lambda r: None, clock=lambda: now[0],
                      off_loop=lambda m, t: taken.append((m, t)) or True)
    link._loop_thread = -1  # "the loop" is no thread of this test: every call is the reader thread's
    link.transport = _FakeTransport()
    link.sender.start_session(now[0], first_seq=10)
    link.sender.data_to_send()
    link.sender.on_device_frame(11, 0x82, now[0])  # identify answered: the device expects 11
    return link


def test_a_plain_report_read_alone_takes_the_shortcut_with_the_general_paths_result():
    """One whole report frame, nothing buffered, nothing in flight: taken
    off the loop as the general path would, the same report and counters."""
    from test_position import report

    now = [1000]
    taken, delivered = [], []
    link = _open_link_with_off_loop(now, taken, lambda m, t: delivered.append(m))
    frame = encode_message_frame(11, dataclasses.replace(report(), bad_frames=3))
    _feed_on_another_thread(link, frame)
    assert len(taken) == 1 and not delivered
    assert taken[0] == (decode_frame(FrameDecoder().feed(frame)[0]), 1000)
    assert link.counters.messages == 1 and link.off_loop_messages == 1
    assert link.decoder.counters.frames == 1 and link.last_rx_ms == 1000
    # the same bytes split in two reads take the general path: the same outcome
    now[0] = 1010
    _feed_on_another_thread(link, frame[:7])
    _feed_on_another_thread(link, frame[7:])
    assert len(taken) == 2 and taken[1] == (taken[0][0], 1010)
    assert link.counters.messages == 2 and link.decoder.counters.frames == 2


def test_a_report_that_acknowledges_a_command_takes_the_general_path():
    """With a command in flight the report's seq byte acknowledges it: the
    sender must see the frame, so the shortcut is not taken."""
    from test_position import report

    now = [1000]
    taken = []
    link = _open_link_with_off_loop(now, taken, lambda m, t: None)
    ticket = link.submit(HostHeartbeat(host_time_ms=1))  # seq 11
    assert not link.acknowledged(ticket)
    _feed_on_another_thread(link, encode_message_frame(12, report()))
    assert link.acknowledged(ticket), "the report's frame acknowledged the command"
    assert len(taken) == 1 and link.counters.messages == 1


def test_a_corrupted_report_read_alone_is_counted_as_the_general_path_counts_it():
    from test_position import report

    now = [1000]
    taken = []
    link = _open_link_with_off_loop(now, taken, lambda m, t: None)
    frame = bytearray(encode_message_frame(11, report()))
    frame[20] ^= 0x40
    _feed_on_another_thread(link, bytes(frame))
    assert not taken and link.counters.messages == 0
    assert link.decoder.counters.bad_crc == 1, "the shortcut refused it; the decoder's rules counted it"
