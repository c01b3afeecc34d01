"""Text -> syntax tree, reporting every syntax error at once.

The grammar is in routines/LANGUAGE.md. The parser is line-oriented: a line
holds one command (or a repeat/end keyword), optionally followed by a `;`
comment. An error on a line is reported and parsing goes on with the next
line, so a file's errors all come out together.
"""

from __future__ import annotations

import re
from decimal import Decimal

from .diagnostics import Diagnostic, DiagnosticSink, RoutineError
from .syntax import Blank, Comment, LinkMove, Number, Repeat, Routine, Statement, TimedMove, Wait

MAX_ROUTINE_BYTES = 1 << 20  # a 10,000-line routine is ~150 KB
MAX_LINES = 100_000
MAX_LINE_LENGTH = 1000  # of a line's code, before any comment and not counting indentation
MAX_DECIMALS = 3
MAX_NUMBER_LENGTH = 12
MAX_DURATION_S = Decimal(3600)  # one t move or one wait; a whole session is bounded in compile
MAX_REPEAT_COUNT = 1000
MAX_NESTING = 8

_TOKEN = re.compile(
    r"""
    (?P<space>[ \t]+)
  | (?P<comment>;(?P<text>.*))
  | (?P<word>[A-Za-z]+)[ \t]*(?P<number>[+-]?(?:\d+(?:\.\d*)?|\.\d+))?
  | (?P<stray>[+-]?(?:\d+(?:\.\d*)?|\.\d+))
  | (?P<bad>.)
    """,
    re.VERBOSE | re.ASCII,  # only 0-9 are digits: a look-alike must never become an angle
)
_LINE_BREAK = re.compile(r"\r\n|\r|\n")
_COMMANDS = "a, b, d, t, repeat or end"


def _too_big(size: int, filename: str) -> RoutineError:
    return RoutineError([Diagnostic(1, 1, f"the routine is {size} bytes, more than the {MAX_ROUTINE_BYTES} allowed", filename)])


def decode(data: bytes, filename: str = "<routine>") -> str:
    """Bytes of a routine file -> text: UTF-8 with or without a byte-order mark,
    or UTF-16 with one (Windows Notepad's "Unicode")."""
    if len(data) > MAX_ROUTINE_BYTES:
        raise _too_big(len(data), filename)
    encoding = "utf-8"
    if data.startswith(b"\xef\xbb\xbf"):
        data = data[3:]
    elif data.startswith((b"\xff\xfe", b"\xfe\xff")):
        encoding = "utf-16"
    try:
        return data.decode(encoding)
    except UnicodeDecodeError as exc:
        before = data[: exc.start].decode(encoding, errors="replace")
        lines = _LINE_BREAK.split(before)
        message = f"not {encoding.upper()} text (byte 0x{data[exc.start]:02x}); save the routine as UTF-8"
        raise RoutineError([Diagnostic(len(lines), len(lines[-1]) + 1, message, filename)]) from None


class _Word:
    __slots__ = ("letters", "number", "column", "number_column")

    def __init__(self, letters: str, number: str | None, column: int, number_column: int):
        self.letters = letters
        self.number = number
        self.column = column
        self.number_column = number_column

    def text(self) -> str:
        return self.letters + (self.number or "")


class _Frame:
    """An open repeat block (or the routine's top level). A block whose
    header was wrong is still opened, so its `end` matches it, but it is
    never added to the routine."""

    def __init__(self, opener: tuple[int, int, Number | None, str | None] | None, errors_before: int = 0):
        self.opener = opener
        self.errors_before = errors_before
        self.body: list[Statement] = []

    def add(self, statement: Statement) -> None:
        if isinstance(statement, Blank):
            if not self.body or isinstance(self.body[-1], Blank):
                return  # no leading blank, no runs of blanks
        self.body.append(statement)

    def finish(self) -> tuple[Statement, ...]:
        while self.body and isinstance(self.body[-1], Blank):
            self.body.pop()
        return tuple(self.body)


def parse(text: str, filename: str = "<routine>") -> Routine:
    """Parses routine text; raises RoutineError with every syntax error found."""
    sink = DiagnosticSink(filename)
    if len(text) > MAX_ROUTINE_BYTES:
        raise _too_big(len(text), filename)
    if text.startswith("\ufeff"):
        text = text[1:]
    lines = _LINE_BREAK.split(text)
    if len(lines) > MAX_LINES:
        raise RoutineError([Diagnostic(MAX_LINES + 1, 1, f"the routine has more than {MAX_LINES} lines", filename)])
    stack = [_Frame(None)]
    for line_no, raw in enumerate(lines, start=1):
        line = raw.rstrip(" \t")
        code = line.partition(";")[0].strip(" \t")
        if len(code) > MAX_LINE_LENGTH:
            sink.error(line_no, 1, f"the line's commands are longer than {MAX_LINE_LENGTH} characters")
            continue
        words, comment = _tokens(line, line_no, sink)
        if words is None:
            continue
        _statement(words, comment, line_no, stack, sink)
    while len(stack) > 1:
        line_no, column, _, _ = stack.pop().opener
        sink.error(line_no, column, "this repeat block is never closed: expected 'end'")
    sink.raise_if_any()
    return Routine(stack[0].finish(), filename)


def _tokens(line: str, line_no: int, sink: DiagnosticSink) -> tuple[list[_Word] | None, str | None]:
    words: list[_Word] = []
    comment = None
    for match in _TOKEN.finditer(line):
        kind = match.lastgroup
        column = match.start() + 1
        if kind == "space":
            continue
        if kind in ("comment", "text"):
            comment = match.group("text").strip()
            break
        if kind in ("word", "number"):
            number = match.group("number")
            number_column = match.start("number") + 1 if number else match.end() + 1
            words.append(_Word(match.group("word").lower(), number, column, number_column))
        elif kind == "stray":
            sink.error(line_no, column, f"expected a command ({_COMMANDS}) before the number '{match.group()}'")
            return None, None
        else:
            sink.error(line_no, column, _unexpected(match.group()))
            return None, None
    return words, comment


def _unexpected(char: str) -> str:
    shown = repr(char) if char.isprintable() else f"U+{ord(char):04X}"
    hint = {",": " (use '.' for decimals: 12.5)", "°": " (angles are plain degrees: a30)"}.get(char, "")
    return f"unexpected character {shown}{hint}; expected a command ({_COMMANDS}) or ';' comment"


def _number(word: _Word, what: str, line_no: int, sink: DiagnosticSink) -> Number | None:
    if word.number is None:
        sink.error(line_no, word.number_column, f"expected a number after '{word.letters}' ({what})")
        return None
    if len(word.number) > MAX_NUMBER_LENGTH:
        sink.error(line_no, word.number_column, f"number '{word.number[:20]}' is too long (at most {MAX_NUMBER_LENGTH} characters)")
        return None
    _, dot, decimals = word.number.partition(".")
    if dot and len(decimals) > MAX_DECIMALS:
        sink.error(line_no, word.number_column, f"'{word.number}' has more than {MAX_DECIMALS} decimal places")
        return None
    return Number(Decimal(word.number), word.number_column)


def _duration(word: _Word, what: str, line_no: int, sink: DiagnosticSink) -> Number | None:
    number = _number(word, what, line_no, sink)
    if number is None:
        return None
    if number.value <= 0:
        sink.error(line_no, number.column, f"{what} must be greater than 0 s, got {number.value}")
        return None
    if number.value > MAX_DURATION_S:
        sink.error(line_no, number.column, f"{what} must be at most {MAX_DURATION_S} s, got {number.value}")
        return None
    return number


def _statement(words: list[_Word], comment: str | None, line_no: int, stack: list[_Frame], sink: DiagnosticSink) -> None:
    frame = stack[-1]
    if not words:
        frame.add(Comment(comment, line_no) if comment is not None else Blank(line_no))
        return
    head, rest = words[0], words[1:]
    letters = head.letters
    if letters == "t":
        _timed_move(head, rest, comment, line_no, frame, sink)
        return
    if letters == "repeat":
        errors_before = sink.count
        count = _repeat_count(head, line_no, sink)
        _no_more(rest, "repeat", line_no, sink)
        if len(stack) > MAX_NESTING:
            sink.error(line_no, head.column, f"repeat blocks are nested deeper than {MAX_NESTING}")
        stack.append(_Frame((line_no, head.column, count, comment), errors_before))
        return
    if letters == "end":
        if head.number is not None:
            sink.error(line_no, head.number_column, "'end' takes no number")
            return
        if not _no_more(rest, "end", line_no, sink):
            return
        if len(stack) == 1:
            sink.error(line_no, head.column, "'end' without a matching 'repeat'")
            return
        block = stack.pop()
        opener_line, opener_column, count, opener_comment = block.opener
        body = block.finish()
        if sink.count > block.errors_before:
            return  # its header or body is wrong and already reported
        if not any(not isinstance(s, (Comment, Blank)) for s in body):
            sink.error(opener_line, opener_column, "this repeat block has no commands")
            return
        stack[-1].add(Repeat(count, body, opener_comment, comment, opener_line, opener_column))
        return
    if letters in ("a", "b"):
        link = "femur" if letters == "a" else "tibia"
        angle = _number(head, f"the {link} angle in degrees", line_no, sink)
        if _no_more(rest, letters, line_no, sink) and angle is not None:
            frame.add(LinkMove(link, angle, comment, line_no, head.column))
        return
    if letters == "d":
        duration = _duration(head, "the wait in seconds", line_no, sink)
        if _no_more(rest, "d", line_no, sink) and duration is not None:
            frame.add(Wait(duration, comment, line_no, head.column))
        return
    sink.error(line_no, head.column, f"unknown command '{head.text()}'; expected {_COMMANDS}")


def _no_more(rest: list[_Word], command: str, line_no: int, sink: DiagnosticSink) -> bool:
    if not rest:
        return True
    extra = rest[0]
    hint = " (to move both links together write t<seconds>a<deg>b<deg>)" if command in ("a", "b") else ""
    sink.error(line_no, extra.column, f"unexpected '{extra.text()}' after '{command}': one command per line{hint}")
    return False


def _repeat_count(head: _Word, line_no: int, sink: DiagnosticSink) -> Number | None:
    count = _number(head, "how many times", line_no, sink)
    if count is None:
        return None
    if count.value != count.value.to_integral_value() or not 1 <= count.value <= MAX_REPEAT_COUNT:
        sink.error(line_no, count.column, f"repeat count must be a whole number from 1 to {MAX_REPEAT_COUNT}, got {count.value}")
        return None
    return count


def _timed_move(head: _Word, rest: list[_Word], comment: str | None, line_no: int, frame: _Frame, sink: DiagnosticSink) -> None:
    duration = _duration(head, "the move time in seconds", line_no, sink)
    angles: dict[str, Number | None] = {}
    ok = duration is not None
    for word in rest:
        if word.letters not in ("a", "b"):
            sink.error(line_no, word.column, f"expected 'a<deg>' or 'b<deg>' in a t move, found '{word.text()}'")
            return
        if word.letters in angles:
            sink.error(line_no, word.column, f"'{word.letters}' given twice in one t move")
            return
        link = "femur" if word.letters == "a" else "tibia"
        angles[word.letters] = _number(word, f"the {link} angle in degrees", line_no, sink)
        ok = ok and angles[word.letters] is not None
    if not angles:
        sink.error(line_no, head.number_column + len(head.number or ""), "expected 'a<deg>' and/or 'b<deg>' after the t move's time")
        return
    if ok:
        frame.add(TimedMove(duration, angles.get("a"), angles.get("b"), comment, line_no, head.column))
