"""How the scenario schema words its keys: each key's type (as TOML or numpydoc words), default, allowed range,
unit and meaning, for the scenario reference page (`ridelab.reference`) and the sections' own docstrings
(`ridelab.scenario`). Imports nothing of ridelab: the schema can use it without the command line.
"""

from __future__ import annotations

import types
import typing
from typing import Any

from pydantic import BaseModel
from pydantic.fields import FieldInfo

__all__: list[str] = []  # internal: no public names (see the API reference)


class _Words(typing.NamedTuple):
    """How `_type_words` writes a type: for the scenario file's reader (TOML words, markdown) or for numpydoc."""

    literal: typing.Callable[[tuple[Any, ...]], str]
    union: str  # (between the alternatives)
    optional: str  # (after them, when None is one of them)
    mapping: typing.Callable[[str, str], str]  # (key type, value type)
    scalars: dict[str, str]
    model: str | None  # (a nested section; None: its class name)


#: The scenario reference page's words: `float` is a TOML number, a nested section a table, alternatives `a | b`.
TOML_WORDS = _Words(
    literal=lambda args: " \\| ".join(f'`"{a}"`' if isinstance(a, str) else f"`{a}`" for a in args),
    union=" \\| ", optional="", mapping=lambda _k, v: f"table of {v}",
    scalars={"float": "number", "int": "integer", "str": "string", "bool": "boolean", "dict": "table"}, model="table",
)
#: numpydoc's words: `{"a", "b"}`, `float or None`, `dict of str to float`.
NUMPYDOC_WORDS = _Words(
    literal=lambda args: "{" + ", ".join(repr(a).replace("'", '"') for a in args) + "}",
    union=" or ", optional=" or None", mapping=lambda k, v: f"dict of {k} to {v}", scalars={}, model=None,
)


def _type_words(annotation: Any, words: _Words) -> str:
    """A field's type in words (`TOML_WORDS`: `number`, `"a" | "b"`, `list of number`; `NUMPYDOC_WORDS`: `float`,
    `{"a", "b"}`, `list of float`, `float or None`)."""
    origin, args = typing.get_origin(annotation), typing.get_args(annotation)
    if origin is typing.Annotated:
        return _type_words(args[0], words)
    if origin is typing.Literal:
        return words.literal(args)
    if origin in (typing.Union, types.UnionType):
        text = words.union.join(dict.fromkeys(_type_words(a, words) for a in args if a is not type(None)))
        return text + words.optional if type(None) in args else text
    if origin in (list, tuple):
        return f"list of {_type_words(args[0], words)}" if args else "list"
    if origin is dict:  # (dict[K, V]; a bare dict is a scalar below)
        return words.mapping(_type_words(args[0], words), _type_words(args[1], words))
    if isinstance(annotation, type):
        if issubclass(annotation, BaseModel) and words.model is not None:
            return words.model
        return words.scalars.get(annotation.__name__, annotation.__name__)
    return str(annotation)


def _bounds(f: FieldInfo) -> str:
    """The range a field allows (`> 0`, `0 .. 1`), from its constraints (also those inside its annotation)."""
    found: list[str] = []

    def visit(meta: Any) -> None:
        for name, sym in (("gt", ">"), ("ge", ">="), ("lt", "<"), ("le", "<="), ("min_length", "length >="),
                          ("max_length", "length <=")):  # fmt: skip
            v = getattr(meta, name, None)
            if v is not None:
                found.append(f"{sym} {v}")

    for m in f.metadata:
        visit(m)
    stack = [f.annotation]
    while stack:
        a = stack.pop()
        if typing.get_origin(a) is typing.Annotated:
            for m in typing.get_args(a)[1:]:
                if isinstance(m, FieldInfo):
                    for mm in m.metadata:
                        visit(mm)
                else:
                    visit(m)
        stack.extend(typing.get_args(a)[:1] if typing.get_origin(a) is typing.Annotated else typing.get_args(a))
    return ", ".join(dict.fromkeys(found))


def _default(f: FieldInfo) -> str:
    if f.default_factory is not None:
        try:
            v = f.default_factory()  # type: ignore[call-arg]
        except TypeError:
            return "(built in)"
        if v in ({}, []):
            return "none"
        nested = isinstance(v, dict) and not all(isinstance(x, str | int | float) for x in v.values())
        return "(built in)" if nested else f"`{v}`"
    if f.default is None:
        return "absent"
    return f"`{f.default}`"


def _escape(text: str) -> str:
    return text.replace("|", "\\|").replace("\n", " ")


def model_table(model: type[BaseModel]) -> str:
    """One section's keys as a markdown table: key, type, default, allowed range, unit and meaning."""
    rows = ["| key | type | default | allowed | unit and meaning |", "|---|---|---|---|---|"]
    for name, f in model.model_fields.items():
        rows.append(f"| `{name}` | {_type_words(f.annotation, TOML_WORDS)} | {_default(f)} | {_bounds(f) or '-'} | "
                    f"{_escape(f.description or '')} |")  # fmt: skip
    return "\n".join(rows)


def field_parameters(model: type[BaseModel]) -> str:
    """A numpydoc `Parameters` section of a scenario section's keys, generated from its schema.

    Parameters
    ----------
    model : type of pydantic.BaseModel
        One section of the scenario schema (`ridelab.scenario.schema`).

    Returns
    -------
    str
        The section: every key with its type, its unit and meaning, its allowed range and its default.
    """
    out = ["Parameters", "----------"]
    for name, f in model.model_fields.items():
        if f.default_factory is not None:
            default = "default: the built-in table"
        elif f.default is None:
            default = "optional"
        else:
            default = f"default {f.default!r}"
        extra = "; ".join(b for b in (_bounds(f), default) if b)
        human = name.replace("_", " ").capitalize()
        out += [f"{name} : {_type_words(f.annotation, NUMPYDOC_WORDS)}", f"    {human} — {f.description or name} ({extra})."]
    return "\n".join(out)
