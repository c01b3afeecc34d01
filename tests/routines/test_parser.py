from decimal import Decimal

import pytest

from rehap_routines import RoutineError, decode, parse
from rehap_routines.parser import MAX_NESTING
from rehap_routines.syntax import Blank, Comment, LinkMove, Number, Repeat, TimedMove, Wait


def errors(text, filename="r.rehap"):
    with pytest.raises(RoutineError) as caught:
        parse(text, filename)
    return [str(d) for d in caught.value.diagnostics]


def n(value):
    return Number(Decimal(str(value)))


def test_the_papers_four_commands():
    body = parse("a30\nb45\nd2\nt5a10b20\n").body
    assert body == (
        LinkMove("femur", n(30)),
        LinkMove("tibia", n(45)),
        Wait(n(2)),
        TimedMove(n(5), n(10), n(20)),
    )


def test_commands_are_case_insensitive_and_may_be_spaced():
    assert parse("T5A10B20").body == parse("t5 a10 b20").body == parse("t 5 a 10 b 20").body


def test_t_with_one_link_and_either_order():
    assert parse("t5a10").body == (TimedMove(n(5), n(10), None),)
    assert parse("t5b10").body == (TimedMove(n(5), None, n(10)),)
    assert parse("t5b20a10").body == parse("t5a10b20").body


def test_decimals_and_signs():
    assert parse("a-5.25\nb+.5\nd0.125").body == (LinkMove("femur", n(-5.25)), LinkMove("tibia", n(0.5)), Wait(n(0.125)))


def test_windows_files_from_the_paper_app_are_accepted():
    data = b"\xef\xbb\xbfa30  \r\nb45\t\r\n\r\nt5a10b20 \r\n"
    assert parse(decode(data)).body == parse("a30\nb45\n\nt5a10b20\n").body


def test_comments_are_kept_and_blank_runs_folded():
    body = parse("\n\n; start\na30 ; up\n\n\n\nb5\n\n").body
    assert body == (Comment("start"), LinkMove("femur", n(30), "up"), Blank(), LinkMove("tibia", n(5)))


def test_repeat_blocks_nest():
    body = parse("repeat 3\n  a10\n  REPEAT 2 ; inner\n    b5\n  end\nend ; done\n").body
    assert body == (
        Repeat(n(3), (LinkMove("femur", n(10)), Repeat(n(2), (LinkMove("tibia", n(5)),), "inner")), None, "done"),
    )


def test_error_format_names_file_line_and_column():
    assert errors("a10\n  x5\n") == ["r.rehap:2:3: unknown command 'x5'; expected a, b, d, t, repeat or end"]


def test_every_error_in_a_file_is_reported_at_once():
    found = errors("q1\na\nd0\nt5\nt5a1a2\nend\nrepeat 1.5\n")
    assert [e.split(": ", 1)[0] for e in found] == [
        "r.rehap:1:1", "r.rehap:2:2", "r.rehap:3:2", "r.rehap:4:3", "r.rehap:5:5", "r.rehap:6:1", "r.rehap:7:1", "r.rehap:7:8",
    ]
    assert "expected a number after 'a'" in found[1]
    assert "greater than 0" in found[2]
    assert "expected 'a<deg>' and/or 'b<deg>'" in found[3]
    assert "given twice" in found[4]
    assert "without a matching 'repeat'" in found[5]
    assert "never closed" in found[6] and "whole number" in found[7]


def test_zero_and_negative_durations_are_errors():
    for text in ("d0", "d-1", "t0a5", "t-2b5"):
        assert "must be greater than 0" in errors(text)[0]


def test_huge_numbers_get_the_languages_error():
    assert "too long" in errors("a" + "9" * 50)[0]
    assert "at most 3600" in errors("d99999")[0]
    assert "more than 3 decimal places" in errors("a1.23456")[0]


def test_one_command_per_line():
    assert "one command per line" in errors("a30 b40")[0]


def test_unclosed_and_empty_blocks():
    assert errors("repeat 2\na1\n") == ["r.rehap:1:1: this repeat block is never closed: expected 'end'"]
    assert errors("repeat 2\n; nothing\nend") == ["r.rehap:1:1: this repeat block has no commands"]


def test_absurd_repeat_counts_and_depths():
    assert "from 1 to 1000" in errors("repeat 1000000\na1\nend")[0]
    deep = "repeat 2\n" * (MAX_NESTING + 1) + "a1\n" + "end\n" * (MAX_NESTING + 1)
    assert f"nested deeper than {MAX_NESTING}" in errors(deep)[0]
    parse("repeat 2\n" * MAX_NESTING + "a1\n" + "end\n" * MAX_NESTING)  # exactly the limit is fine


def test_control_characters_and_non_ascii_outside_comments():
    assert "U+0000" in errors("a1\x00")[0]
    assert "'é'" in errors("é")[0]
    assert parse("a1 ; rodilla en extensión").body[0].comment == "rodilla en extensión"


def test_non_utf8_bytes_are_located():
    with pytest.raises(RoutineError) as caught:
        decode(b"a1\nb2\xff\n", "x.rehap")
    assert str(caught.value) == "x.rehap:2:3: not UTF-8 text (byte 0xff); save the routine as UTF-8"


def test_long_code_is_refused_but_long_comments_are_not():
    assert "longer than 1000" in errors("a1" + " " * 2000 + "x")[0]
    assert parse("a1 ;" + "x" * 5000).body[0].comment == "x" * 5000


def test_only_ascii_digits_are_numbers():
    for text in ("a\u0663\u0660", "a\uff13\uff10", "t\uff15a10"):
        assert "unexpected character" in errors(text)[0]


def test_hints_for_decimal_commas_and_degree_signs():
    assert "use '.' for decimals" in errors("a12,5")[0]
    assert "plain degrees" in errors("a30\u00b0")[0]


def test_a_bad_block_header_or_body_gives_one_error_not_a_cascade():
    assert errors("repeat 0\na1\nend") == ["r.rehap:1:8: repeat count must be a whole number from 1 to 1000, got 0"]
    assert errors("repeat\na1\nend") == ["r.rehap:1:7: expected a number after 'repeat' (how many times)"]
    (only,) = errors("repeat 2\n  a500x\nend")  # and not also "this repeat block has no commands"
    assert only.startswith("r.rehap:2:7: unexpected 'x' after 'a'")


def test_huge_files_are_refused_up_front():
    with pytest.raises(RoutineError, match="more than the 1048576 allowed"):
        decode(b"a1\n" * 400_000)
    with pytest.raises(RoutineError, match="more than 100000 lines"):
        parse("\n" * 100_001)


def test_a_file_full_of_errors_keeps_100_and_counts_the_rest():
    with pytest.raises(RoutineError) as caught:
        parse("x\n" * 5000)
    assert len(caught.value.diagnostics) == 100 and caught.value.total == 5000
    assert str(caught.value).endswith("... and 4900 more errors")


def test_non_utf8_position_counts_cr_line_ends_and_characters():
    with pytest.raises(RoutineError, match=r"^<routine>:3:2: not UTF-8"):
        decode(b"a1\ra2\ra\xff")
    with pytest.raises(RoutineError, match=r"^<routine>:1:8: not UTF-8"):
        decode("; \u00e9\u00e9\u00e9\u00e9 ".encode() + b"\xff")


def test_utf16_files_with_a_byte_order_mark_are_read():
    assert parse(decode("a30\r\nb5\r\n".encode("utf-16"))) == parse("a30\nb5")
