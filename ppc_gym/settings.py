"""The one settings layer: every YAML file and settings mapping (tasks, gain sets, search spaces, RL
settings, planner / bounds / trajectory settings) is read through a pydantic model derived from
`Settings`, and every bad value fails the same way, with a one-line ValueError

    FILE: key 'KEY': expected WHAT, given VALUE

Models are strict: unknown keys are errors, numbers must be finite reals (YAML's `true` is no
number, and `.nan` none either), a whole number where one is needed, a boolean where a switch is.
"""

from __future__ import annotations

import re
from typing import Annotated, ClassVar, TypeVar

from pydantic import BaseModel, ConfigDict, Field, ValidationError

M = TypeVar("M", bound="Settings")

# Finite reals, as the models' fields declare them.
Positive = Annotated[float, Field(gt=0)]
NonNegative = Annotated[float, Field(ge=0)]
Fraction = Annotated[float, Field(gt=0, le=1)]  # (0, 1]
Count = Annotated[int, Field(ge=1)]
NonNegativeInt = Annotated[int, Field(ge=0)]


class Settings(BaseModel):
    """Base of every settings model: frozen, strict, unknown keys rejected."""

    model_config = ConfigDict(extra="forbid", strict=True, allow_inf_nan=False, frozen=True)

    @classmethod
    def from_dict(cls: type[M], raw, source: str | None = None) -> M:
        """The model of a mapping; `source` (a file; default the model's name) starts its errors."""
        source = source or cls.__name__
        if raw is None:
            raw = {}
        if not isinstance(raw, dict):
            raise SettingsError(source, None, "a mapping of keys to values", raw)
        try:
            return cls.model_validate(raw)
        except ValidationError as exc:
            raise ValueError(describe(exc, source, cls)) from None


class SettingsError(ValueError):
    """A bad setting: which file (or source), which key, what was expected and what was given."""

    def __init__(self, source: str, key: str | None, expected: str, given, indices=()):
        where = f"key {_where(key, list(indices))}: " if key else ""
        super().__init__(f"{source}: {where}expected {expected}, given {shown(given)}")


class Described(str):
    """A given value described in words, shown as it is (no quotes)."""

    def __repr__(self) -> str:
        return str(self)


def shown(value) -> str:
    """A value as the error prints it (short)."""
    text = repr(value.tolist() if hasattr(value, "tolist") else value)
    return text if len(text) <= 200 else text[:200] + "..."


# pydantic names the member of a union an error came from in the error's location ('list[float]',
# "literal['search']", 'constrained-float', ...): those parts are no keys of the file.
_MEMBER = re.compile(
    r"^(list|dict|tuple|float|int|str|bool|literal|constrained-|function-|tagged-union|union|nullable)"
)


def _key(loc, model=None) -> tuple[str, list[int], object]:
    """(dotted key, list indices, the model holding the last key) of an error location:
    'bounds.samples', or 'w1' and [0]."""
    names, indices, holder = [], [], model
    for part in loc:
        if isinstance(part, int):
            indices.append(part)
        elif _MEMBER.match(part) or model is _UNION:  # a union member (by type, or by tag): no key
            model = _member(holder, names[-1], part) if model is _UNION else model
        else:
            names.append(part)
            holder, model = model, _nested(model, part)
    return ".".join(names), indices, holder


_UNION = object()  # the next location part names a member of a union of models (its tag)


def _nested(model, name: str):
    """The model of field `name` of model (_UNION for a union of models), else None."""
    field = model.model_fields.get(name) if isinstance(model, type) and issubclass(model, BaseModel) else None
    annotation = getattr(field, "annotation", None)
    members = [
        a for a in getattr(annotation, "__args__", (annotation,)) if isinstance(a, type) and issubclass(a, BaseModel)
    ]
    return members[0] if len(members) == 1 else _UNION if members else None


def _member(holder, name: str, tag: str):
    """The model of a tagged union field's member named by tag (its discriminator's value)."""
    for member in getattr(holder.model_fields[name].annotation, "__args__", ()):
        literal = getattr(member, "model_fields", {}).get(holder.model_fields[name].discriminator)
        if literal is not None and tag in getattr(literal.annotation, "__args__", ()):
            return member
    return None


def _where(key: str, indices: list[int]) -> str:
    entry = "" if not indices else f" entry {indices[0]}" if len(indices) == 1 else f" entry {tuple(indices)}"
    return f"{key!r}{entry}"


def _expected(error: dict) -> str:
    msg = error["msg"]
    for prefix in ("Input should be ", "Value error, "):
        msg = msg.removeprefix(prefix)
    if error["type"] == "too_short":
        return f"at least {error['ctx']['min_length']} entries"
    if error["type"] in ("greater_than", "greater_than_equal", "less_than", "less_than_equal"):
        msg = "a number " + msg
    for pydantic_words, ours in (
        ("a valid number", "a finite number"),
        ("a valid integer", "a whole number"),
        ("a valid boolean", "true or false"),
        ("a valid string", "a string"),
        ("a valid list", "a list"),
        ("a valid dictionary", "a mapping"),
    ):
        msg = msg.replace(pydantic_words, ours)
    return msg


def describe(exc: ValidationError, source: str, model: type[BaseModel] | None = None) -> str:
    """pydantic's errors as one line: the most specific error of the first key that failed. Of a
    union's alternatives (a number or a list, say), a constraint broken beats a type not matched."""
    errors = [(e, *_key(e["loc"], model)) for e in exc.errors(include_url=False)]
    first = errors[0][1]
    same = [x for x in errors if x[1] == first]
    depth = max(len(x[2]) for x in same)
    deepest = [x for x in same if len(x[2]) == depth]
    broken = [x for x in deepest if not x[0]["type"].endswith("_type") and x[0]["type"] != "literal_error"] or deepest
    error, key, indices, holder = broken[0]
    if error["type"] == "extra_forbidden":
        known = sorted(holder.model_fields) if isinstance(holder, type) and issubclass(holder, BaseModel) else []
        return f"{source}: unknown key {key!r}; known: {known}"
    if error["type"] == "missing":
        missing = [k for e, k, *_ in errors if e["type"] == "missing"]
        return f"{source}: missing key {key!r}" if len(missing) == 1 else f"{source}: missing keys {missing}"
    if error["type"] == "union_tag_invalid":
        ctx = error["ctx"]
        tag_key = ".".join(filter(None, (key, ctx["discriminator"].strip("'"))))
        return str(SettingsError(source, tag_key, f"one of {ctx['expected_tags']}", ctx["tag"]))
    expected = " or ".join(dict.fromkeys(_expected(x[0]) for x in broken))
    return str(SettingsError(source, key or None, expected, error.get("input"), indices))


# ----- gain sets: the keys every controller's gain file has; each controller declares the rest ----
PerJoint = float | list[float]  # one value per joint, or one for every joint
PositivePerJoint = Positive | list[Positive]
NonNegativePerJoint = NonNegative | list[NonNegative]


class GainFile(Settings):
    """A gain-set file's common keys. A controller's `Gains` model (see ppc_gym.control) adds its
    own gains; how a set was found is kept with it (hand-tuned sets record their procedure and the
    runs it took)."""

    controller: str
    description: str = ""
    procedure: str | None = None
    runs: NonNegativeInt | None = None
    unsafe_runs: NonNegativeInt | None = None
    bound_broken_runs: NonNegativeInt | None = None

    PROVENANCE: ClassVar[tuple[str, ...]] = ("procedure", "runs", "unsafe_runs", "bound_broken_runs")
