#!/usr/bin/env python3
"""Generate device/vectors/protocol.json: the shared test vectors of the
Rehap device protocol (device/PROTOCOL.md).

This is a second, deliberately plain implementation of the wire layout,
written from PROTOCOL.md with nothing but the standard library (struct, and
binascii only to cross-check the hand-written CRC-32). The C++ codec
(device/core/protocol) and the gateway's Python codec must both reproduce
every byte in the output. If this script and a codec disagree, the spec
decides which one is wrong.

Run:  python3 device/vectors/make_protocol_vectors.py        (rewrites the JSON)
      python3 device/vectors/make_protocol_vectors.py --check (exit 1 if stale)
"""

import binascii
import json
import math
import pathlib
import struct
import sys

OUT = pathlib.Path(__file__).with_name("protocol.json")

# --------------------------------------------------------------------------
# Frame parameters (PROTOCOL.md section 2 and 5)
SYNC = 0x7E
MIN_FRAME = 5
MAX_FRAME = 120
MAX_PAYLOAD = MAX_FRAME - MIN_FRAME
WINDOW = 8

# --------------------------------------------------------------------------
# Message layouts (PROTOCOL.md section 4), in type-id order.
# Field types: u8 u16 u32 f32, cN = N-byte NUL-padded text. Enums are u8.
LINK_LIMITS = ["min_deg", "max_deg", "max_speed_deg_s"]
LINK_REPORT = ["reference_deg", "position_deg", "velocity_deg_s", "output_duty"]
COUNTERS = ["frames_accepted", "bad_frames", "naks_sent", "overruns", "tx_dropped",
            "faults_raised", "events_emitted", "commands_rejected", "last_completed_segment_id"]
EVENT = [("event_index", "u32"), ("device_time_us", "u32")]

MESSAGES = [
    (0x01, "identify_request", [("session_nonce", "u32")]),
    (0x02, "host_heartbeat", [("host_time_ms", "u32")]),
    (0x03, "set_report_rate", [("report_rate_hz", "u16")]),
    (0x04, "configure",
     [(f"{link}_{f}", "f32") for link in ("femur", "tibia") for f in LINK_LIMITS]
     + [("controller", "u8"), ("patient_height_m", "f32"), ("patient_weight_kg", "f32"),
        ("resistance_sensitivity", "f32"), ("config_crc", "u32")]),
    (0x05, "queue_segment",
     [("segment_id", "u32"), ("duration_ms", "u32"), ("femur_start_deg", "f32"),
      ("femur_end_deg", "f32"), ("tibia_start_deg", "f32"), ("tibia_end_deg", "f32")]),
    (0x10, "estop", []),
    (0x11, "hold", []),
    (0x12, "resume", []),
    (0x13, "cancel", []),
    (0x14, "clear_fault", [("fault_code", "u16")]),
    (0x15, "discomfort", []),
    (0x16, "unlock", [("config_crc", "u32")]),
    (0x17, "set_position", [("femur_deg", "f32"), ("tibia_deg", "f32")]),
    (0x80, "ack", []),
    (0x81, "nak", [("reason", "u8")]),
    (0x82, "identify_response",
     [("protocol_hash", "u32"), ("boot_id", "u32"), ("queue_capacity", "u8"),
      ("max_frame_bytes", "u8"), ("window_frames", "u8"), ("firmware_version", "c32"),
      ("session_nonce", "u32"), ("position_valid", "u8")]),
    (0x83, "device_heartbeat",
     [("device_time_us", "u32"), ("boot_id", "u32"), ("state", "u8"), ("position_valid", "u8")]),
    (0x84, "state_report",
     [("device_time_us", "u32"), ("state", "u8"), ("queue_credits", "u8"), ("fault_code", "u16"),
      ("config_crc", "u32"), ("segment_id", "u32"), ("segment_elapsed_ms", "u32")]
     + [(f"{link}_{f}", "f32") for link in ("femur", "tibia") for f in LINK_REPORT]
     + [(c, "u32") for c in COUNTERS] + [("position_valid", "u8")]),
    (0xA0, "fault_raised", EVENT + [("fault_code", "u16"), ("femur_deg", "f32"), ("tibia_deg", "f32")]),
    (0xA1, "resistance_detected",
     EVENT + [("link_mask", "u8"), ("femur_deg", "f32"), ("tibia_deg", "f32")]),
    (0xA2, "segment_completed", EVENT + [("segment_id", "u32")]),
    (0xA3, "hold_reached", EVENT + [("femur_deg", "f32"), ("tibia_deg", "f32")]),
    (0xA4, "command_rejected",
     EVENT + [("rejected_type", "u8"), ("reason", "u8"), ("detail", "u32")]),
    (0xA5, "position_set",
     EVENT + [("femur_deg", "f32"), ("tibia_deg", "f32"), ("femur_was_deg", "f32"),
              ("tibia_was_deg", "f32")]),
]
BY_NAME = {name: (type_id, fields) for type_id, name, fields in MESSAGES}
STOP_COMMANDS = {0x10, 0x11, 0x15}
ENUM_RANGES = {  # (message, field): allowed values
    ("configure", "controller"): range(0, 2),
    ("nak", "reason"): range(1, 3),
    ("device_heartbeat", "state"): range(0, 6),
    ("state_report", "state"): range(0, 6),
    ("command_rejected", "reason"): range(1, 10),
}

STRUCT_CODE = {"u8": "B", "u16": "H", "u32": "I", "f32": "f"}


def struct_format(fields):
    fmt = "<B"
    for _, kind in fields:
        fmt += f"{kind[1:]}s" if kind.startswith("c") else STRUCT_CODE[kind]
    return fmt


# --------------------------------------------------------------------------
# Checksums


def crc16(data):
    """CRC-16/MCRF4XX (Klipper's crc16_ccitt): reflected 0x1021, init 0xFFFF."""
    crc = 0xFFFF
    for byte in data:
        crc ^= byte
        for _ in range(8):
            crc = (crc >> 1) ^ 0x8408 if crc & 1 else crc >> 1
    return crc


def crc32(data):
    crc = 0xFFFFFFFF
    for byte in data:
        crc ^= byte
        for _ in range(8):
            crc = (crc >> 1) ^ 0xEDB88320 if crc & 1 else crc >> 1
    return crc ^ 0xFFFFFFFF


def fnv1a32(data):
    h = 0x811C9DC5
    for byte in data:
        h = ((h ^ byte) * 0x01000193) & 0xFFFFFFFF
    return h


assert crc16(b"123456789") == 0x6F91
assert crc32(b"123456789") == 0xCBF43926 == binascii.crc32(b"123456789")


def description():
    lines = [f"rehap-protocol max_frame_bytes={MAX_FRAME} window_frames={WINDOW} crc16=mcrf4xx-le sync=7e"]
    for type_id, name, fields in MESSAGES:
        lines.append(" ".join([f"{type_id:02x}", name] + [f"{f}:{k}" for f, k in fields]))
    return "\n".join(lines) + "\n"


PROTOCOL_HASH = fnv1a32(description().encode("ascii"))

# --------------------------------------------------------------------------
# Encoding


def f32(x):
    """The value as float32 would hold it; vectors only use exact ones."""
    return struct.unpack("<f", struct.pack("<f", x))[0]


def encode_payload(name, values):
    type_id, fields = BY_NAME[name]
    assert set(values) == {f for f, _ in fields}, (name, set(values) ^ {f for f, _ in fields})
    args = []
    for field, kind in fields:
        value = values[field]
        if kind.startswith("c"):
            text = value.encode("ascii")
            assert len(text) < int(kind[1:])
            args.append(text)  # struct pads with NULs
        elif kind == "f32":
            assert f32(value) == value or math.isnan(value), (name, field, value)
            args.append(value)
        else:
            args.append(value)
    return struct.pack(struct_format(fields), type_id, *args)


def seal_configure(values):
    values = dict(values, config_crc=0)
    payload = encode_payload("configure", values)
    values["config_crc"] = crc32(payload[:-4])
    return values


def encode_frame(seq, payload):
    assert len(payload) <= MAX_PAYLOAD
    head = bytes([len(payload) + MIN_FRAME, seq]) + payload
    return head + struct.pack("<H", crc16(head)) + bytes([SYNC])


# --------------------------------------------------------------------------
# Reference decoders: frames (PROTOCOL.md 2.3) and payloads (4).


def decode_stream(data):
    """Feed bytes one at a time; return (frames, errors, counters). "at" is the
    index of the byte whose arrival produced the frame or error. Every byte
    ends up in exactly one of: a frame, filler_bytes, discarded_bytes, or
    (at the end) buffered."""
    buf, hunting, frames, errors = bytearray(), False, [], []
    counters = {"frames": 0, "bad_length": 0, "missing_sync": 0, "bad_crc": 0,
                "filler_bytes": 0, "discarded_bytes": 0}

    def reject(at, error):
        nonlocal buf, hunting
        counters[error] += 1
        errors.append({"at": at, "error": error})
        del buf[:1]  # the length byte; the hunt for a sync starts after it
        counters["discarded_bytes"] += 1
        hunting = True

    for index, byte in enumerate(data):
        buf.append(byte)
        while True:
            if hunting:
                if SYNC not in buf:
                    counters["discarded_bytes"] += len(buf)
                    buf.clear()
                    break
                at = buf.index(SYNC)
                counters["discarded_bytes"] += at
                counters["filler_bytes"] += 1
                del buf[:at + 1]
                hunting = False
            if not buf:
                break
            length = buf[0]
            if length == SYNC:  # filler
                counters["filler_bytes"] += 1
                del buf[:1]
                continue
            if length < MIN_FRAME or length > MAX_FRAME:
                reject(index, "bad_length")
                continue
            if len(buf) < length:
                break
            if buf[length - 1] != SYNC:
                reject(index, "missing_sync")
                continue
            head = bytes(buf[:length - 3])
            if struct.unpack("<H", bytes(buf[length - 3:length - 1]))[0] != crc16(head):
                reject(index, "bad_crc")
                continue
            counters["frames"] += 1
            frames.append({"at": index, "seq": buf[1], "payload_hex": head[2:].hex()})
            del buf[:length]
    counters["buffered"] = len(buf)
    return frames, errors, counters


def decode_payload(payload):
    """Return ("ok", name, values) or (status, None, None)."""
    if not payload:
        return "empty", None, None
    for type_id, name, fields in MESSAGES:
        if payload[0] != type_id:
            continue
        fmt = struct_format(fields)
        if len(payload) != struct.calcsize(fmt):
            return "malformed", None, None
        raw = struct.unpack(fmt, payload)[1:]
        values = {}
        for (field, kind), value in zip(fields, raw):
            if kind.startswith("c"):
                text, nul, rest = value.partition(b"\0")
                if not nul or rest.strip(b"\0") or any(c < 0x20 or c > 0x7E for c in text):
                    return "malformed", None, None
                value = text.decode("ascii")
            elif kind == "f32" and type_id < 0x80 and not math.isfinite(value):
                return "malformed", None, None
            if (name, field) in ENUM_RANGES and value not in ENUM_RANGES[(name, field)]:
                return "malformed", None, None
            values[field] = value
        return "ok", name, values
    return "unknown_type", None, None


class Receiver:
    """The device's reliable receiver (PROTOCOL.md 5.2)."""

    def __init__(self):
        self.expected = 0
        self.nak_outstanding = False
        self.session_nonce = None  # no session yet

    def frame(self, seq, payload):
        out = {"verdict": None, "reply": "none", "act_on_stop": False, "session_restart": False,
               "repeat_identify": False}
        kind = payload[0] if payload else 0
        status, _, values = decode_payload(payload)
        repeat = False
        if kind == 0x01 and status == "ok":
            # A new nonce opens a session at any seq; the session's own nonce
            # again (a resend, a stale copy) never rewinds.
            repeat = values["session_nonce"] == self.session_nonce
            if not repeat:
                out["session_restart"] = seq != self.expected
                self.expected = seq
                self.session_nonce = values["session_nonce"]
        ahead = (seq - self.expected) % 256
        if ahead == 0:
            self.expected = (self.expected + 1) % 256
            self.nak_outstanding = False
            out.update(verdict="deliver", reply="ack")
        elif ahead >= 128:
            out.update(verdict="duplicate", reply="ack", repeat_identify=repeat)
        else:
            out.update(verdict="out_of_order", act_on_stop=kind in STOP_COMMANDS)
            self._nak(out, "out_of_order")
        out["next_expected_seq"] = self.expected
        return out

    def bad_frame(self):
        out = {"verdict": "bad_frame", "reply": "none", "act_on_stop": False, "session_restart": False,
               "repeat_identify": False}
        self._nak(out, "bad_frame")
        out["next_expected_seq"] = self.expected
        return out

    def _nak(self, out, reason):
        if not self.nak_outstanding:
            self.nak_outstanding = True
            out["reply"] = "nak"
            out["nak_reason"] = reason


# --------------------------------------------------------------------------
# The vectors

FIRMWARE = "rehap-fw 0.1.0 due"
CONFIGURE = seal_configure({
    "femur_min_deg": -10.0, "femur_max_deg": 95.5, "femur_max_speed_deg_s": 10.0,
    "tibia_min_deg": 0.0, "tibia_max_deg": 110.25, "tibia_max_speed_deg_s": 7.5,
    "controller": 1, "patient_height_m": 1.75, "patient_weight_kg": 75.5,
    "resistance_sensitivity": 0.5, "config_crc": 0})
CONFIGURE_PAPER = seal_configure(dict(CONFIGURE, controller=0, resistance_sensitivity=0.0,
                                      femur_min_deg=-0.0))
STATE_REPORT = {
    "device_time_us": 123456789, "state": 3, "queue_credits": 14, "fault_code": 0,
    "config_crc": CONFIGURE["config_crc"], "segment_id": 42, "segment_elapsed_ms": 1250,
    "femur_reference_deg": 30.5, "femur_position_deg": 30.25, "femur_velocity_deg_s": 2.125,
    "femur_output_duty": 0.375, "tibia_reference_deg": 45.0, "tibia_position_deg": 44.875,
    "tibia_velocity_deg_s": -1.5, "tibia_output_duty": -0.25,
    "frames_accepted": 1000, "bad_frames": 2, "naks_sent": 3, "overruns": 0, "tx_dropped": 1,
    "faults_raised": 0, "events_emitted": 41, "commands_rejected": 1,
    "last_completed_segment_id": 41, "position_valid": 1}

MESSAGE_CASES = [
    # (case name, message, seq, fields)
    ("identify_request", "identify_request", 0, {"session_nonce": 0x1D2C3B4A}),
    ("identify_request_any_seq", "identify_request", 0xA5, {"session_nonce": 0xFFFFFFFF}),
    ("identify_request_new_nonce", "identify_request", 0, {"session_nonce": 0x00C0FFEE}),
    ("host_heartbeat", "host_heartbeat", 7, {"host_time_ms": 86400000}),
    ("set_report_rate_default", "set_report_rate", 8, {"report_rate_hz": 100}),
    ("set_report_rate_off", "set_report_rate", 9, {"report_rate_hz": 0}),
    ("configure_rehap", "configure", 10, CONFIGURE),
    ("configure_paper_negative_zero", "configure", 11, CONFIGURE_PAPER),
    ("queue_segment", "queue_segment", 12,
     {"segment_id": 1, "duration_ms": 4000, "femur_start_deg": 0.0, "femur_end_deg": 45.0,
      "tibia_start_deg": 10.0, "tibia_end_deg": 90.0}),
    ("queue_segment_extremes", "queue_segment", 255,
     {"segment_id": 0xFFFFFFFF, "duration_ms": 0xFFFFFFFF, "femur_start_deg": -180.0,
      "femur_end_deg": 180.0, "tibia_start_deg": 0.0078125, "tibia_end_deg": -3.4028234663852886e38}),
    ("estop", "estop", 13, {}),
    ("hold", "hold", 14, {}),
    ("resume", "resume", 15, {}),
    ("cancel", "cancel", 16, {}),
    ("clear_fault", "clear_fault", 17, {"fault_code": 0x0203}),
    ("discomfort", "discomfort", 18, {}),
    ("unlock", "unlock", 19, {"config_crc": CONFIGURE["config_crc"]}),
    ("set_position", "set_position", 19, {"femur_deg": 12.5, "tibia_deg": -0.0}),
    ("ack", "ack", 20, {}),
    ("nak_bad_frame", "nak", 20, {"reason": 1}),
    ("nak_out_of_order", "nak", 20, {"reason": 2}),
    ("identify_response", "identify_response", 1,
     {"protocol_hash": PROTOCOL_HASH, "boot_id": 0xDEADBEEF, "queue_capacity": 16,
      "max_frame_bytes": MAX_FRAME, "window_frames": WINDOW, "firmware_version": FIRMWARE,
      "session_nonce": 0x1D2C3B4A, "position_valid": 1}),
    ("identify_response_longest_version", "identify_response", 1,
     {"protocol_hash": PROTOCOL_HASH, "boot_id": 1, "queue_capacity": 16,
      "max_frame_bytes": MAX_FRAME, "window_frames": WINDOW, "firmware_version": "x" * 31,
      "session_nonce": 0, "position_valid": 0}),
    ("device_heartbeat", "device_heartbeat", 21,
     {"device_time_us": 4294967295, "boot_id": 0x12345678, "state": 1, "position_valid": 1}),
    ("device_heartbeat_position_unknown", "device_heartbeat", 21,
     {"device_time_us": 1000, "boot_id": 0x12345678, "state": 1, "position_valid": 0}),
    ("state_report", "state_report", 22, STATE_REPORT),
    ("state_report_fault", "state_report", 23,
     dict(STATE_REPORT, state=5, fault_code=0x0102, queue_credits=0, segment_id=0,
          segment_elapsed_ms=0, femur_output_duty=0.0, tibia_output_duty=0.0, faults_raised=1,
          position_valid=0)),
    ("fault_raised", "fault_raised", 24,
     {"event_index": 42, "device_time_us": 123460000, "fault_code": 0x0102, "femur_deg": 31.5,
      "tibia_deg": 44.75}),
    ("resistance_detected", "resistance_detected", 24,
     {"event_index": 43, "device_time_us": 123470000, "link_mask": 2, "femur_deg": 31.5,
      "tibia_deg": 44.75}),
    ("segment_completed", "segment_completed", 24,
     {"event_index": 44, "device_time_us": 123480000, "segment_id": 42}),
    ("hold_reached", "hold_reached", 24,
     {"event_index": 45, "device_time_us": 123490000, "femur_deg": 31.5, "tibia_deg": 44.75}),
    ("command_rejected", "command_rejected", 24,
     {"event_index": 46, "device_time_us": 123500000, "rejected_type": 0x05, "reason": 5,
      "detail": 43}),
    ("command_rejected_position_unknown", "command_rejected", 24,
     {"event_index": 47, "device_time_us": 123510000, "rejected_type": 0x16, "reason": 9,
      "detail": 0}),
    ("position_set", "position_set", 24,
     {"event_index": 48, "device_time_us": 123520000, "femur_deg": 12.5, "tibia_deg": 30.0,
      "femur_was_deg": 0.25, "tibia_was_deg": -4.75}),
]


def message_vectors():
    out = []
    for case, name, seq, values in MESSAGE_CASES:
        payload = encode_payload(name, values)
        status, decoded_name, decoded = decode_payload(payload)
        assert status == "ok" and decoded_name == name
        assert all(decoded[k] == v or (isinstance(v, float) and math.isnan(v)) for k, v in values.items())
        assert struct.pack("<f", -0.0) != struct.pack("<f", 0.0)
        out.append({
            "case": case, "message": name, "type_id": BY_NAME[name][0], "seq": seq,
            "fields": values, "payload_hex": payload.hex(), "frame_hex": encode_frame(seq, payload).hex(),
        })
    return out


def payload_of(case):
    for c, name, seq, values in MESSAGE_CASES:
        if c == case:
            return encode_payload(name, values)
    raise KeyError(case)


def with_byte(data, index, value):
    data = bytearray(data)
    data[index] = value
    return bytes(data)


def payload_vectors():
    """Payloads a decoder must refuse (or, for reports, accept as they are)."""
    nan = struct.pack("<f", float("nan"))
    inf = struct.pack("<f", float("inf"))
    segment = payload_of("queue_segment")
    configure = payload_of("configure_rehap")
    report = payload_of("state_report")
    ident = payload_of("identify_response")
    version_at = 1 + 4 + 4 + 3
    cases = [
        ("empty", b"", "empty"),
        ("unknown_type_00", b"\x00", "unknown_type"),
        ("unknown_type_06", b"\x06" + bytes(8), "unknown_type"),
        ("unknown_type_7f", b"\x7f", "unknown_type"),
        ("unknown_type_ff", b"\xff", "unknown_type"),
        ("queue_segment_one_byte_short", segment[:-1], "malformed"),
        ("queue_segment_one_byte_long", segment + b"\x00", "malformed"),
        ("estop_with_a_field", b"\x10\x00", "malformed"),
        ("queue_segment_nan_angle", segment[:9] + nan + segment[13:], "malformed"),
        ("queue_segment_infinite_angle", segment[:13] + inf + segment[17:], "malformed"),
        ("configure_nan_limit", configure[:1] + nan + configure[5:], "malformed"),
        ("configure_controller_2", with_byte(configure, 25, 2), "malformed"),
        ("nak_reason_0", b"\x81\x00", "malformed"),
        ("nak_reason_3", b"\x81\x03", "malformed"),
        ("state_report_state_6", with_byte(report, 5, 6), "malformed"),
        ("command_rejected_reason_0", with_byte(payload_of("command_rejected"), 10, 0), "malformed"),
        ("command_rejected_reason_10", with_byte(payload_of("command_rejected"), 10, 10), "malformed"),
        ("identify_request_without_nonce", b"\x01", "malformed"),
        ("set_position_nan_angle", payload_of("set_position")[:1] + nan + payload_of("set_position")[5:],
         "malformed"),
        ("set_position_one_byte_short", payload_of("set_position")[:-1], "malformed"),
        ("identify_response_version_unterminated", ident[:version_at] + b"v" * 32, "malformed"),
        ("identify_response_version_control_char",
         with_byte(ident, version_at + 2, 0x0A), "malformed"),
        ("identify_response_text_after_nul",
         with_byte(ident, version_at + len(FIRMWARE) + 2, ord("z")), "malformed"),
        # Reports may carry whatever the device measured: non-finite floats
        # decode (the host decides what a NaN position means).
        ("state_report_nan_position", report[:25] + nan + report[29:], "ok"),  # femur_position_deg at 25
    ]
    out = []
    for case, payload, expect in cases:
        status, name, _ = decode_payload(payload)
        assert status == expect, (case, status, expect)
        out.append({"case": case, "payload_hex": payload.hex(), "expect": expect,
                    **({"message": name} if name else {})})
    return out


def stream_vectors():
    hb = lambda seq: encode_frame(seq, payload_of("host_heartbeat"))  # noqa: E731
    ack = encode_frame(3, payload_of("ack"))
    segment = encode_frame(12, payload_of("queue_segment"))
    report = encode_frame(22, payload_of("state_report"))
    max_frame = encode_frame(0x42, bytes((i * 7 + 0x7E) & 0xFF for i in range(MAX_PAYLOAD)))
    sync_inside = encode_frame(5, b"\x7e\x7e\x05\x7e")
    flipped = with_byte(segment, 6, segment[6] ^ 0x01)
    cases = [
        ("one_frame", hb(1)),
        ("back_to_back", hb(1) + ack + report),
        ("leading_and_filler_sync", b"\x7e" + hb(1) + b"\x7e\x7e\x7e" + hb(2)),
        ("empty_payload", encode_frame(9, b"")),
        ("max_payload", max_frame),
        ("sync_bytes_inside_payload", sync_inside),
        ("seq_wrap", hb(254) + hb(255) + hb(0) + hb(1)),
        ("garbage_before_sync", b"\x00\xff\x13\x37" + b"\x7e" + hb(1)),
        ("garbage_length_swallows_next_frame", b"\x08" + hb(1) + hb(2)),
        ("bad_crc_then_good", flipped + hb(1)),
        ("bad_crc_in_crc_bytes", with_byte(hb(1), 7, hb(1)[7] ^ 0x80) + hb(2)),
        ("missing_sync", hb(1)[:-1] + b"\x00" + b"\x7e" + hb(2)),
        ("truncated_frame", segment[:10] + b"\x7e" + hb(1) + b"\x7e" + hb(2)),
        ("truncated_frame_then_filler", segment[:10] + b"\x7e" * 20 + hb(1)),
        ("truncated_at_end", hb(1) + report[:40]),
        ("length_too_long", bytes([MAX_FRAME + 1]) + bytes(10) + b"\x7e" + hb(1)),
        ("length_too_short", b"\x04\x01\x02\x03\x7e" + hb(1)),
        ("length_zero", b"\x00\x7e" + hb(1)),
        ("inserted_byte", segment[:8] + b"\x55" + segment[8:] + b"\x7e" + hb(1)),
        ("dropped_byte", segment[:8] + segment[9:] + b"\x7e" + hb(1)),
    ]
    out = []
    for case, data in cases:
        frames, errors, counters = decode_stream(data)
        out.append({"case": case, "stream_hex": data.hex(), "frames": frames, "errors": errors,
                    "counters": counters})
    return out


def receiver_vectors():
    """Scripts for the device's reliable receiver: each step is a frame (seq +
    message) or a bad frame, with the decision the receiver must make."""
    def hb():
        return payload_of("host_heartbeat")
    scripts = [
        ("in_order_from_identify",
         [(0, "identify_request"), (1, hb()), (2, hb()), (3, "queue_segment")]),
        ("identify_restarts_at_any_seq",
         [(0, "identify_request"), (1, hb()), (200, "identify_request_new_nonce"), (201, hb()), (2, hb())]),
        ("same_nonce_never_rewinds",
         [(0, "identify_request"), (1, hb()), (2, "resume"), (1, "identify_request"), (2, "resume"),
          (3, hb()), (0, "identify_request"), (4, hb())]),
        ("same_nonce_at_expected_is_delivered_without_restart",
         [(0, "identify_request"), (1, "identify_request"), (2, hb())]),
        ("identify_without_nonce_does_not_restart",
         [(0, "identify_request"), (1, hb()), (9, b"\x01"), (2, hb())]),
        ("duplicate_is_acked_not_delivered",
         [(0, "identify_request"), (1, hb()), (1, hb()), (0, "identify_request_dup"), (2, hb())]),
        ("lost_frame_naks_once_then_recovers",
         [(0, "identify_request"), (2, hb()), (3, hb()), (4, hb()), (1, hb()), (2, hb()), (3, hb())]),
        ("out_of_order_stop_acts_early",
         [(0, "identify_request"), (2, "estop"), (3, "hold"), (4, "discomfort"), (5, "resume"),
          (1, hb()), (2, "estop")]),
        ("duplicate_stop_does_not_act",
         [(0, "identify_request"), (1, "estop"), (1, "estop")]),
        ("bad_frames_nak_once",
         [(0, "identify_request"), "bad", "bad", (1, hb()), "bad", (3, hb()), (2, hb())]),
        ("seq_wraps_at_256",
         [(253, "identify_request"), (254, hb()), (255, hb()), (0, hb()), (1, hb()), (255, hb())]),
        ("half_window_boundary",
         [(0, "identify_request"), (128, hb()), (129, hb()), (1, hb())]),
        ("before_identify_expects_zero",
         [(5, hb()), (0, hb()), (1, hb())]),
    ]
    out = []
    for name, steps in scripts:
        rx = Receiver()
        rendered = []
        for step in steps:
            if step == "bad":
                rendered.append({"bad_frame": True, "expect": rx.bad_frame()})
                continue
            seq, body = step
            if isinstance(body, str):
                body = payload_of({"identify_request_dup": "identify_request"}.get(body, body))
            rendered.append({"seq": seq, "payload_hex": body.hex(), "expect": rx.frame(seq, body)})
        out.append({"script": name, "steps": rendered})
    return out


def build():
    return {
        "about": "Shared vectors of the Rehap device protocol (device/PROTOCOL.md). "
                 "Generated by device/vectors/make_protocol_vectors.py; do not edit.",
        "protocol": {
            "max_frame_bytes": MAX_FRAME, "max_payload_bytes": MAX_PAYLOAD,
            "window_frames": WINDOW, "sync": SYNC,
            "description": description(), "hash": PROTOCOL_HASH,
            "hash_hex": f"0x{PROTOCOL_HASH:08x}",
        },
        "checksums": {
            "crc16": [{"data_hex": d.hex(), "crc": crc16(d)}
                      for d in (b"", b"123456789", bytes([0x05, 0x00]), bytes(range(256)))],
            "crc32": [{"data_hex": d.hex(), "crc": crc32(d)}
                      for d in (b"", b"123456789", bytes(range(256)))],
            "fnv1a32": [{"data_hex": d.hex(), "hash": fnv1a32(d)} for d in (b"", b"a", b"foobar")],
        },
        "messages": message_vectors(),
        "payloads": payload_vectors(),
        "streams": stream_vectors(),
        "receiver": receiver_vectors(),
    }


def main():
    text = json.dumps(build(), indent=1, allow_nan=False) + "\n"
    if "--check" in sys.argv[1:]:
        if not OUT.exists() or OUT.read_text() != text:
            print(f"{OUT} is stale: run {pathlib.Path(__file__).name}", file=sys.stderr)
            return 1
        return 0
    OUT.write_text(text)
    print(f"wrote {OUT} (protocol hash 0x{PROTOCOL_HASH:08x})")
    return 0


if __name__ == "__main__":
    sys.exit(main())
