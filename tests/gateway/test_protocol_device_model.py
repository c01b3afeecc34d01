"""A model of the device's end of the link, for testing the host sender.

``ReceiverModel`` is PROTOCOL.md §5.2 (the C++ ``ReliableReceiver``) in a
few lines; it is proven here against every receiver script in the shared
vectors, so the sender tests that drive it over a hostile link test the
sender against the device's real rules, not against the sender's own idea
of them. ``DeviceModel`` wraps it with the gateway's own frame decoder and
replies with an ack or nak frame carrying the next expected seq (and an
identify_response after each identify_request delivered), as the
firmware's DeviceLink does.
"""

from __future__ import annotations

import json
import pathlib

import pytest

from rehap_gateway.protocol import FrameDecoder, FrameError, MessageType, decode_payload, encode_message_frame
from rehap_gateway.protocol import PROTOCOL_HASH, Ack, DecodeError, IdentifyResponse, Nak, NakReason

VECTORS = json.loads((pathlib.Path(__file__).parents[2] / "device/vectors/protocol.json").read_text())
IDENTITY = IdentifyResponse(protocol_hash=PROTOCOL_HASH, boot_id=0xDEADBEEF, queue_capacity=16,
                            max_frame_bytes=120, window_frames=8, firmware_version="device model")
STOPS = {MessageType.ESTOP, MessageType.HOLD, MessageType.DISCOMFORT}


class ReceiverModel:
    def __init__(self) -> None:
        self.expected = 0
        self.nak_outstanding = False
        self.session_nonce: int | None = None

    def frame(self, seq: int, payload: bytes) -> dict:
        kind = payload[0] if payload else 0
        out = {"verdict": None, "reply": "none", "act_on_stop": False, "session_restart": False,
               "repeat_identify": False}
        repeat = False
        if kind == MessageType.IDENTIFY_REQUEST:
            try:
                nonce = decode_payload(payload).session_nonce
            except DecodeError:
                nonce = None  # malformed: an ordinary frame, no new session
            repeat = nonce is not None and nonce == self.session_nonce
            if nonce is not None and not repeat:
                out["session_restart"] = seq != self.expected
                self.expected = seq
                self.session_nonce = nonce
        ahead = (seq - self.expected) & 0xFF
        if ahead == 0:
            self.expected = (self.expected + 1) & 0xFF
            self.nak_outstanding = False
            out.update(verdict="deliver", reply="ack")
        elif ahead >= 128:
            out.update(verdict="duplicate", reply="ack", repeat_identify=repeat)
        else:
            out.update(verdict="out_of_order", act_on_stop=kind in STOPS)
            self._nak(out, "out_of_order")
        out["next_expected_seq"] = self.expected
        return out

    def bad_frame(self) -> dict:
        out = {"verdict": "bad_frame", "reply": "none", "act_on_stop": False, "session_restart": False,
               "repeat_identify": False}
        self._nak(out, "bad_frame")
        out["next_expected_seq"] = self.expected
        return out

    def _nak(self, out: dict, reason: str) -> None:
        if not self.nak_outstanding:
            self.nak_outstanding = True
            out["reply"] = "nak"
            out["nak_reason"] = reason


class DeviceModel:
    """Bytes in, reply bytes out; records what it delivered and acted on."""

    def __init__(self) -> None:
        self.decoder = FrameDecoder()
        self.receiver = ReceiverModel()
        self.delivered: list = []  # messages, in the order the device executes them
        self.stops_acted_early: list = []

    def receive(self, data: bytes) -> bytes:
        replies = bytearray()
        for event in self.decoder.events(data):
            if isinstance(event, FrameError):
                decision = self.receiver.bad_frame()
            else:
                decision = self.receiver.frame(event.seq, event.payload)
                if decision["verdict"] == "deliver" or decision["act_on_stop"]:
                    message = decode_payload(event.payload)
                    (self.delivered if decision["verdict"] == "deliver" else self.stops_acted_early).append(message)
            if decision["reply"] == "ack":
                replies += encode_message_frame(self.receiver.expected, Ack())
                if event.message_type == MessageType.IDENTIFY_REQUEST and (
                        decision["verdict"] == "deliver" or decision["repeat_identify"]):
                    replies += encode_message_frame(self.receiver.expected, IDENTITY)
            elif decision["reply"] == "nak":
                reason = NakReason.BAD_FRAME if decision["nak_reason"] == "bad_frame" else NakReason.OUT_OF_ORDER
                replies += encode_message_frame(self.receiver.expected, Nak(reason=reason))
        return bytes(replies)


@pytest.mark.parametrize("script", VECTORS["receiver"], ids=lambda s: s["script"])
def test_device_model_follows_every_receiver_script(script):
    receiver = ReceiverModel()
    for step in script["steps"]:
        if step.get("bad_frame"):
            assert receiver.bad_frame() == step["expect"]
        else:
            assert receiver.frame(step["seq"], bytes.fromhex(step["payload_hex"])) == step["expect"]
