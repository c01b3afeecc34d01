"""The routine's syntax tree. Places (line, column) are kept for messages but
do not take part in equality, so a routine formatted and parsed again equals
the original."""

from __future__ import annotations

from dataclasses import dataclass, field
from decimal import Decimal
from typing import Union


@dataclass(frozen=True)
class Number:
    value: Decimal
    column: int = field(default=0, compare=False)


@dataclass(frozen=True)
class LinkMove:
    """`a<deg>` / `b<deg>`: one link to an angle at the patient's safe speed."""

    link: str  # "femur" or "tibia"
    angle: Number
    comment: str | None = None
    line: int = field(default=0, compare=False)
    column: int = field(default=0, compare=False)


@dataclass(frozen=True)
class TimedMove:
    """`t<sec>a<deg>b<deg>`: both links (or one) to their angles in exactly <sec>."""

    duration: Number
    femur: Number | None
    tibia: Number | None
    comment: str | None = None
    line: int = field(default=0, compare=False)
    column: int = field(default=0, compare=False)


@dataclass(frozen=True)
class Wait:
    """`d<sec>`: hold the limb still."""

    duration: Number
    comment: str | None = None
    line: int = field(default=0, compare=False)
    column: int = field(default=0, compare=False)


@dataclass(frozen=True)
class Repeat:
    """`repeat <n>` ... `end`: the body <n> times."""

    count: Number
    body: tuple["Statement", ...]
    comment: str | None = None
    end_comment: str | None = None
    line: int = field(default=0, compare=False)
    column: int = field(default=0, compare=False)


@dataclass(frozen=True)
class Comment:
    """A line holding only a comment."""

    text: str
    line: int = field(default=0, compare=False)


@dataclass(frozen=True)
class Blank:
    """One blank line between statements (runs of them are folded into one)."""

    line: int = field(default=0, compare=False)


Statement = Union[LinkMove, TimedMove, Wait, Repeat, Comment, Blank]


@dataclass(frozen=True)
class Routine:
    body: tuple[Statement, ...]
    filename: str = field(default="<routine>", compare=False)
