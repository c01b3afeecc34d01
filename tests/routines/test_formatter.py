from rehap_routines import format_routine, parse


def fmt(text):
    return format_routine(parse(text))


def test_canonical_form_is_the_papers_compact_lowercase():
    assert fmt("T 5.0 B20 A+010\nA30.50\nD 2\n") == "t5a10b20\na30.5\nd2\n"


def test_repeat_bodies_are_indented_and_comments_kept():
    text = "; warm\nREPEAT 2 ;twice\nb10\n\n\nrepeat 3\nd1;rest\nend\nend   ;   done\n"
    assert fmt(text) == "; warm\nrepeat 2  ; twice\n  b10\n\n  repeat 3\n    d1  ; rest\n  end\nend  ; done\n"


def test_negative_zero_and_empty_routine():
    assert fmt("a-0\n") == "a0\n"
    assert fmt("") == "" and fmt("\n\n") == ""


def test_formatting_is_idempotent_and_round_trips():
    text = "a1\n;x\n\nrepeat 2\n t1.5a2b3 ;y\nend\n"
    once = fmt(text)
    assert fmt(once) == once
    assert parse(once) == parse(text)
