"""Limits: the device's hard envelope and a patient's limits, one type for both.

Every layer that checks limits (routine save, gateway compile, device queue,
control loop) uses these numbers. The hard envelope lives in envelope.json,
which the firmware build also reads, so Python and C++ cannot disagree.
"""

from __future__ import annotations

import json
from importlib import resources

from pydantic import BaseModel, ConfigDict, Field, ValidationError, ValidationInfo, field_validator, model_validator

LINKS = ("femur", "tibia")

# Set once the envelope is loaded below; every Limits made after that must lie inside it.
_envelope: "Limits | None" = None

#: Slower than this is no exercise at all (CPM machines start at 0.25 deg/s);
#: the floor also keeps every computed duration finite.
MIN_SPEED_DEG_S = 0.1
MAX_LIMITS_BYTES = 64 * 1024
LINK_LETTER = {"femur": "a", "tibia": "b"}


class LinkLimits(BaseModel):
    """Allowed range and speed of one link, in degrees and degrees per second."""

    model_config = ConfigDict(frozen=True, extra="forbid", strict=True)

    min_deg: float = Field(allow_inf_nan=False)
    max_deg: float = Field(allow_inf_nan=False)
    max_speed_deg_s: float = Field(ge=MIN_SPEED_DEG_S, allow_inf_nan=False)

    @model_validator(mode="after")
    def _ordered(self) -> "LinkLimits":
        if self.min_deg >= self.max_deg:
            raise ValueError(f"min_deg ({self.min_deg:g}) must be below max_deg ({self.max_deg:g})")
        return self

    def contains(self, angle_deg: float) -> bool:
        return self.min_deg <= angle_deg <= self.max_deg

    def range_text(self) -> str:
        return f"{self.min_deg:g}..{self.max_deg:g} deg"


class Limits(BaseModel):
    """Limits for both links, e.g. a patient's prescribed range of motion and speed."""

    model_config = ConfigDict(frozen=True, extra="forbid", strict=True)

    femur: LinkLimits
    tibia: LinkLimits

    @field_validator("femur", "tibia")
    @classmethod
    def _inside_envelope(cls, mine: LinkLimits, info: ValidationInfo) -> LinkLimits:
        if _envelope is None:  # this is the envelope itself being built
            return mine
        hard = _envelope.link(info.field_name)
        if mine.min_deg < hard.min_deg or mine.max_deg > hard.max_deg:
            raise ValueError(f"the range {mine.range_text()} is outside the device envelope {hard.range_text()}")
        if mine.max_speed_deg_s > hard.max_speed_deg_s:
            raise ValueError(f"max_speed_deg_s {mine.max_speed_deg_s:g} is above the device cap {hard.max_speed_deg_s:g}")
        return mine

    def link(self, name: str) -> LinkLimits:
        return getattr(self, name)


def _load_envelope() -> tuple[Limits, float]:
    raw = json.loads(resources.files(__package__).joinpath("envelope.json").read_text("utf-8"))
    default_speed = float(raw.pop("default_speed_deg_s"))
    raw.pop("_comment", None)
    return Limits.model_validate(raw), default_speed


#: The device's hard envelope: nothing may ever command beyond it.
ENVELOPE, DEFAULT_SPEED_DEG_S = _load_envelope()
_envelope = ENVELOPE

#: What applies when no patient limits are given: the whole envelope, at the
#: default safe speed (REFERENCE: default 10 deg/s, hard cap 30 deg/s).
DEFAULT_LIMITS = Limits(
    femur=ENVELOPE.femur.model_copy(update={"max_speed_deg_s": DEFAULT_SPEED_DEG_S}),
    tibia=ENVELOPE.tibia.model_copy(update={"max_speed_deg_s": DEFAULT_SPEED_DEG_S}),
)


class LimitsError(ValueError):
    """A limits document that is not valid; the message names file and field."""


class _DuplicateKey(Exception):
    pass


def _no_duplicate_keys(pairs: list[tuple[str, object]]) -> dict:
    keys = [key for key, _ in pairs]
    for key in keys:
        if keys.count(key) > 1:
            raise _DuplicateKey(key)
    return dict(pairs)


def parse_limits(text: str, source: str = "<limits>") -> Limits:
    """Reads limits from JSON text (format in routines/LANGUAGE.md#limits-file)."""
    if len(text) > MAX_LIMITS_BYTES:
        raise LimitsError(f"{source}: {len(text)} characters, more than the {MAX_LIMITS_BYTES} a limits file may have")
    try:
        data = json.loads(text, object_pairs_hook=_no_duplicate_keys)
    except json.JSONDecodeError as exc:
        raise LimitsError(f"{source}:{exc.lineno}:{exc.colno}: not valid JSON: {exc.msg}") from None
    except RecursionError:
        raise LimitsError(f"{source}: nested too deeply to be a limits file") from None
    except _DuplicateKey as exc:
        raise LimitsError(f"{source}: the key {exc.args[0]!r} appears twice") from None
    try:
        return Limits.model_validate(data)
    except ValidationError as exc:
        lines = []
        for err in exc.errors():
            where = ".".join(str(p) for p in err["loc"]) or "(top level)"
            msg = err["msg"].removeprefix("Value error, ")
            lines.append(f"{source}: {where}: {msg}")
        raise LimitsError("\n".join(lines)) from None
