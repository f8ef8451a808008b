"""MkDocs hook: the key reference, generated at build time from the scenario's pydantic models.

A page that holds ``<!-- keys: scenario -->`` or ``<!-- keys: experiment -->`` gets the tables of
every key of that file, each with its type, default, unit and meaning (the field's
``description``, its unit in brackets at its start: ``[m/s] ...``), so a key added to the code
appears in the docs and one removed disappears. ``tests/test_docs.py`` fails on a key without a
description.
"""

from __future__ import annotations

import re
import sys
import types
import typing
from pathlib import Path

# The tree this file is in documents itself, whatever postcrash is installed.
sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "plugin"))

from annotated_types import Ge, Gt, Le, Lt  # noqa: E402
from pydantic import BaseModel  # noqa: E402
from pydantic.fields import FieldInfo  # noqa: E402

MARKER = re.compile(r"<!-- keys: (scenario|experiment) -->")
UNIT = re.compile(r"^\[([^\]]+)\]\s*")


def roots() -> dict[str, list[tuple[str, type[BaseModel]]]]:
    """The files' models: (the table a model is read from, the model); every section within
    one is found from its fields."""
    from postcrash.batch.experiment import ExperimentFile
    from postcrash.scenario import Scenario

    return {"scenario": [("", Scenario)],
            "experiment": [("", ExperimentFile)]}


def sections(prefix: str, model: type[BaseModel]) -> list[tuple[str, type[BaseModel]]]:
    """``(table, model)`` for the model and every section within it, each section under its
    parent; a section class met more than once (``[control]``, also ``collision.striker.control``
    and ``contacts.control``) is listed once, at its shallowest table."""
    home: dict[type[BaseModel], str] = {model: prefix}
    level = [(prefix, model)]
    while level:  # breadth first: a class's first table is its shallowest
        following = []
        for table, section in level:
            for sub_table, sub in subsections(table, section):
                if sub not in home:
                    home[sub] = sub_table
                    following.append((sub_table, sub))
        level = following

    def walk(table: str, section: type[BaseModel]) -> list[tuple[str, type[BaseModel]]]:
        found = [(table, section)]
        for sub_table, sub in subsections(table, section):
            if home[sub] == sub_table:
                found += walk(sub_table, sub)
        return found

    return walk(prefix, model)


def subsections(table: str, model: type[BaseModel]) -> list[tuple[str, type[BaseModel]]]:
    """The sections a model's fields hold, with their tables."""
    found = []
    for name, info in model.model_fields.items():
        sub_table = f"{table}.{name}" if table else name
        if typing.get_origin(info.annotation) is dict:
            sub_table += ".KEY"  # a table of sections, one a key: [vary] "collision.vy0" = {...}
        for sub in section_models(info.annotation):  # a section or a list of it: once
            if (sub_table, sub) not in found:
                found.append((sub_table, sub))
    return found


def section_models(annotation: typing.Any) -> list[type[BaseModel]]:
    """The pydantic models an annotation holds (a section, an optional one, a list of them)."""
    if isinstance(annotation, type) and issubclass(annotation, BaseModel):
        return [annotation]
    return [m for arg in typing.get_args(annotation) for m in section_models(arg)]


def type_name(annotation: typing.Any) -> str:
    """A reader's name for a field's type: ``float > 0``, ``"a" | "b"``, ``[control]``."""
    origin = typing.get_origin(annotation)
    args = typing.get_args(annotation)
    if origin is typing.Annotated:
        return type_name(args[0]) + constraints(args[1:])
    if origin is typing.Literal:
        return " \\| ".join(f'`"{a}"`' if isinstance(a, str) else f"`{a}`" for a in args)
    if origin in (typing.Union, types.UnionType):
        names = [type_name(a) for a in args if a is not type(None)]
        return " or ".join(names)
    if origin is list:
        return f"list of {type_name(args[0])}" if args else "list"
    if origin is dict:
        return "table"
    if isinstance(annotation, type) and issubclass(annotation, BaseModel):
        return "section"
    return {float: "float", int: "int", str: "string", bool: "bool"}.get(
        annotation, getattr(annotation, "__name__", str(annotation)))


def constraints(metadata: typing.Iterable[typing.Any]) -> str:
    words = []
    for item in metadata:
        for m in item.metadata if isinstance(item, FieldInfo) else [item]:
            if isinstance(m, Gt):
                words.append(f"> {m.gt}")
            elif isinstance(m, Ge):
                words.append(f"≥ {m.ge}")
            elif isinstance(m, Lt):
                words.append(f"< {m.lt}")
            elif isinstance(m, Le):
                words.append(f"≤ {m.le}")
    return (" " + ", ".join(words)) if words else ""


def default_text(info: FieldInfo) -> str:
    if info.is_required():
        return "required"
    value = info.get_default(call_default_factory=True)
    if value is None:
        return "unset"
    if isinstance(value, BaseModel):
        given = value.model_dump(exclude_unset=True)
        return ", ".join(f"`{k} = {toml(v)}`" for k, v in given.items()) or "its defaults"
    return f"`{toml(value)}`"


def toml(value: typing.Any) -> str:
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, str):
        return f'"{value}"'
    if isinstance(value, float):
        return f"{value:.6g}" if value != int(value) else f"{value:.1f}"
    if isinstance(value, list):
        return "[" + ", ".join(toml(v) for v in value) + "]"
    if isinstance(value, dict):
        return "{" + ", ".join(f"{k} = {toml(v)}" for k, v in value.items()) + "}"
    return str(value)


def split_unit(description: str) -> tuple[str, str]:
    """(unit, meaning) of a description: ``"[m/s] The speed"`` → ``("m/s", "The speed")``."""
    m = UNIT.match(description)
    if m is None:
        return "", description
    return ("" if m.group(1) == "-" else m.group(1)), description[m.end():]


def key_tables(which: str) -> str:
    """The markdown of every key of a file: a table a section."""
    out = []
    for root, model in roots()[which]:
        for table, section in sections(root, model):
            title = f"`[{table}]`" if table else "Top-level keys"
            out += [f"### {title}", ""]
            doc = (section.__doc__ or "").strip()
            if doc and section.__doc__ != BaseModel.__doc__:
                out += [" ".join(doc.split()), ""]
            out += ["| key | type | default | unit | meaning |", "|---|---|---|---|---|"]
            for name, info in section.model_fields.items():
                unit, meaning = split_unit(info.description or "")
                meaning = meaning.replace("|", "\\|")
                kind = type_name(info.annotation) + constraints(info.metadata)
                out.append(f"| `{name}` | {kind} | {default_text(info)} | {unit} | "
                           f"{meaning} |")
            out.append("")
    return "\n".join(out)


def on_page_markdown(markdown: str, **_: typing.Any) -> str:
    return MARKER.sub(lambda m: key_tables(m.group(1)), markdown)
