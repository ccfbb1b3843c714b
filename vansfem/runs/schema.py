"""The typed scene schema: strict pydantic v2 dataclasses whose errors read as one-line `SceneError`s.

Every section of a scene (`vansfem.runs.scene`) is a frozen `pydantic.dataclasses.dataclass` built by
`section`: fields are typed strictly (a string is never a number, ``1`` is never ``true``, ``1.5`` is never
an integer), every number must be finite, and the ranges live on the fields (``Real(gt=0, le=4)``), so
that the same declaration gives the check, the message and the JSON Schema for editors
(`json_schema`, committed as scenes/scene.schema.json). The sections stay ordinary dataclasses for the
rest of the code: `dataclasses.replace` revalidates, `dataclasses.asdict` and attribute access work.

A pydantic error becomes a `SceneError` naming the field, the value and the allowed range, e.g.
``geometry.aspect_ratio = '0.5' is not a number: allowed a number in (0, 4]``; a rule that spans fields
raises `SceneError` itself (in ``__post_init__``) and passes through unchanged.
"""

from __future__ import annotations

import functools
import json
import math
import types
import typing
from pathlib import Path
from typing import Annotated, Any, Literal

import annotated_types
import numpy as np
import pydantic
import pydantic.dataclasses
from pydantic import BeforeValidator, ConfigDict, Field, TypeAdapter, ValidationError

__all__ = ["CONFIG", "Int", "Real", "SceneError", "allowed", "json_schema", "section", "write_json_schema"]


class SceneError(ValueError):
    """A scene that cannot be run: names the parameter, its value and the allowed range."""


CONFIG = ConfigDict(strict=True, allow_inf_nan=False, extra="forbid", validate_default=True)
"""Strict types, finite numbers, no unknown keys, defaults checked too."""


def _numpy_scalar(value: Any) -> Any:
    # numpy scalars from array arithmetic are numbers; numpy booleans are not (strict like `bool`)
    if isinstance(value, np.bool_):
        return value
    if isinstance(value, np.integer):
        return int(value)
    if isinstance(value, np.floating):
        return float(value)
    return value


def Real(*, unit: str = "", description: str = "", **bounds: float) -> Any:  # noqa: N802 (a type factory)
    """A finite float field with bounds (gt/ge/lt/le), an optional unit and a description."""
    extra = {"unit": unit} if unit else None
    return Annotated[float, Field(description=description or None, json_schema_extra=extra, **bounds),
                     BeforeValidator(_numpy_scalar)]


def Int(*, unit: str = "", description: str = "", **bounds: int) -> Any:  # noqa: N802 (a type factory)
    """An integer field (never a bool or a float) with bounds (ge/le)."""
    extra = {"unit": unit} if unit else None
    return Annotated[int, Field(description=description or None, json_schema_extra=extra, **bounds),
                     BeforeValidator(_numpy_scalar)]


def _fmt(v: float) -> str:
    return str(v) if isinstance(v, int) else f"{v:g}"


def _interval(metadata: list[Any]) -> str:
    lo = hi = None
    lo_open = hi_open = False
    for m in metadata:
        if isinstance(m, annotated_types.Gt):
            lo, lo_open = m.gt, True
        elif isinstance(m, annotated_types.Ge):
            lo, lo_open = m.ge, False
        elif isinstance(m, annotated_types.Lt):
            hi, hi_open = m.lt, True
        elif isinstance(m, annotated_types.Le):
            hi, hi_open = m.le, False
    if lo is None and hi is None:
        return ""
    left = "(" if lo is None or lo_open else "["
    right = ")" if hi is None or hi_open else "]"
    return f"{left}{'-inf' if lo is None else _fmt(lo)}, {'inf' if hi is None else _fmt(hi)}{right}"


def _alternatives(annotation: Any) -> tuple[list[Any], bool]:
    """The non-None members of a union annotation (or the annotation itself), and whether None is one."""
    if typing.get_origin(annotation) in (typing.Union, types.UnionType):
        args = typing.get_args(annotation)
        return [a for a in args if a is not type(None)], type(None) in args
    return [annotation], False


def _kind(annotation: Any) -> tuple[str, bool]:
    """(what the field holds, whether it may be omitted) from its annotation."""
    members, optional = _alternatives(annotation)
    annotation = members[0]
    origin = typing.get_origin(annotation)
    if origin is Annotated:
        annotation = typing.get_args(annotation)[0]
        origin = typing.get_origin(annotation)
    if origin is Literal:
        choices = [repr(c) for c in typing.get_args(annotation)]
        what = choices[0] if len(choices) == 1 else ", ".join(choices[:-1]) + " or " + choices[-1]
        return what, optional
    if annotation is bool:
        return "true or false", optional
    if annotation is int:
        return "an integer", optional
    if annotation is float:
        return "a number", optional
    if annotation is str:
        return "a string", optional
    return getattr(annotation, "__name__", str(annotation)), optional


def allowed(cls: type, name: str) -> str:
    """The allowed values of field ``name`` of a section class, in words (type, range, unit).

    A union such as ``Real(ge=0, le=1) | Literal["off"] | None`` reads as its first member with that
    member's range and unit, then the other choices: "a number in [0, 1] d or 'off' (or omitted)".
    """
    info = cls.__pydantic_fields__[name]
    what, optional = _kind(info.annotation)
    members, _ = _alternatives(info.annotation)
    metadata, extra = list(info.metadata), info.json_schema_extra
    if typing.get_origin(members[0]) is Annotated:
        # the bounds and the unit of a union's first member live on that member, not on the field
        for m in typing.get_args(members[0])[1:]:
            if isinstance(m, pydantic.fields.FieldInfo):
                metadata += m.metadata
                extra = extra or m.json_schema_extra
    if what == "a string" and any(isinstance(m, annotated_types.MinLen) and m.min_length > 0
                                  for m in metadata):
        what = "a non-empty string"
    rng = _interval(metadata)
    unit = (extra or {}).get("unit", "") if isinstance(extra, dict) else ""
    text = what + (f" in {rng}" if rng else "") + (f" {unit}" if unit else "")
    for member in members[1:]:
        if typing.get_origin(member) is Literal:
            text += "".join(f" or {c!r}" for c in typing.get_args(member))
    return text + (" (or omitted)" if optional else "")


_PROBLEM = {
    "float_type": "is not a number", "int_type": "is not an integer", "bool_type": "is not true or false",
    "string_type": "is not a string", "literal_error": "is not one of the choices",
    "finite_number": "is not finite", "missing_argument": "is missing",
    "string_too_short": "is too short", "string_too_long": "is too long",
    "dataclass_exact_type": "is not a table of this section", "dataclass_type": "is not a table",
}


def _message(cls: type, prefix: str, error: dict[str, Any]) -> str:
    loc = error.get("loc", ())
    name = str(loc[0]) if loc else ""
    path = f"{prefix}.{name}" if prefix and name else (name or prefix)
    fields = getattr(cls, "__pydantic_fields__", {})
    if name in fields:
        what = allowed(cls, name)
    else:
        what = str(error.get("msg", ""))
    kind = error.get("type", "")
    problem = _PROBLEM.get(kind, "is out of range")
    if kind == "unexpected_keyword_argument":
        return (f"unknown key {name!r} in {'[' + prefix + ']' if prefix else 'the scene'}: allowed "
                f"{sorted(fields)}")
    value = error.get("input")
    if kind == "missing_argument":
        return f"{path} {problem}: allowed {what}"
    return f"{path} = {_repr(value)} {problem}: allowed {what}"


def _repr(value: Any) -> str:
    if isinstance(value, float) and not math.isfinite(value):
        return str(value)
    text = repr(value)
    return text if len(text) <= 80 else text[:77] + "..."


def _scene_error(cls: type, prefix: str, err: ValidationError) -> SceneError:
    errors = err.errors(include_url=False)
    for e in errors:
        cause = (e.get("ctx") or {}).get("error")
        if isinstance(cause, SceneError):
            return cause
    first = _message(cls, prefix, errors[0])
    if len(errors) > 1:
        # a union reports one error per member for the same field: name only the other fields
        others = sorted({_message(cls, prefix, e).split(" ", 1)[0] for e in errors[1:]}
                        - {first.split(" ", 1)[0]})
        if others:
            first += f" (also invalid: {', '.join(others)})"
    return SceneError(first)


def section(prefix: str):
    """Class decorator: a frozen strict pydantic dataclass whose validation errors are `SceneError`s.

    Args:
        prefix: the section's name in a scene file ("geometry", ...; "" for the scene itself), used to
            name fields as ``prefix.field`` in messages.
    """

    def decorate(cls: type) -> type:
        built = pydantic.dataclasses.dataclass(frozen=True, config=CONFIG)(cls)
        init = built.__init__

        @functools.wraps(init)
        def __init__(self, *args: Any, **kwargs: Any) -> None:  # noqa: N807
            try:
                init(self, *args, **kwargs)
            except ValidationError as err:
                raise _scene_error(built, prefix, err) from None

        built.__init__ = __init__
        built.__scene_prefix__ = prefix
        return built

    return decorate


def check(name: str, value: Any, ok: bool, allowed_text: str, why: str = "") -> None:
    """Raise `SceneError` ``name = value is out of range: allowed …`` unless ``ok``."""
    if not ok:
        raise SceneError(f"{name} = {_repr(value)} is out of range: allowed {allowed_text}"
                         + (f" ({why})" if why else ""))


def json_schema(scene_class: type) -> dict[str, Any]:
    """The JSON Schema (draft 2020-12) of a scene file, for editors (TOML language servers read it)."""
    schema = TypeAdapter(scene_class).json_schema(mode="validation")
    schema["$schema"] = "https://json-schema.org/draft/2020-12/schema"
    schema["title"] = "vansfem scene"
    return schema


def write_json_schema(scene_class: type, path: str | Path) -> Path:
    """Write `json_schema` to ``path`` (sorted keys, 2-space indent, trailing newline)."""
    path = Path(path)
    path.write_text(json.dumps(json_schema(scene_class), indent=2, sort_keys=True, ensure_ascii=False) + "\n")
    return path

