"""Reading a scenario: TOML, ``--set`` overrides, the keywords of a plugin call, and the error
a user sees for a bad one (the file, the key, the value, what was expected).

Validation happens here, once, at the edge; everything past ``load_scenario`` trusts its input.
"""

from __future__ import annotations

import re
import tomllib
import typing
from pathlib import Path
from typing import Any

from pydantic import BaseModel, ValidationError

from postcrash.errors import InputError
from postcrash.scenario.core import Scenario


def parse_set(assignment: str) -> tuple[list[str], Any]:
    """``section.key=value`` → (["section", "key"], value); the value is read as TOML, and a
    bare word that is not TOML is taken as a string."""
    key, sep, raw = assignment.partition("=")
    path = key.strip().split(".")
    if not sep or not all(re.fullmatch(r"[A-Za-z0-9_\-]+", p) for p in path):
        raise InputError(f"--set {assignment!r}: expected section.key=value")
    try:
        value = tomllib.loads(f"v = {raw.strip()}")["v"]
    except tomllib.TOMLDecodeError:
        value = raw.strip()
    return path, value


def apply_sets(data: dict, assignments: list[str], source: str) -> dict:
    for assignment in assignments:
        path, value = parse_set(assignment)
        table = data
        for i, part in enumerate(path[:-1]):
            table = table.setdefault(part, {})
            if not isinstance(table, dict):
                raise InputError(f"{source}: --set {assignment}: {'.'.join(path[: i + 1])} "
                                 "is a value, not a section")
        table[path[-1]] = value
    return data


def read_toml(path: Path) -> dict:
    try:
        # utf-8-sig: a byte-order mark (as some Windows editors write) is not part of TOML.
        text = path.read_text(encoding="utf-8-sig")
    except FileNotFoundError:
        raise InputError(f"{path}: no such file; expected a scenario TOML file") from None
    except (IsADirectoryError, PermissionError, UnicodeDecodeError) as e:
        raise InputError(f"{path}: cannot be read ({e}); expected a scenario TOML file") from None
    try:
        return tomllib.loads(text)
    except tomllib.TOMLDecodeError as e:
        raise InputError(f"{path}: not valid TOML: {e}") from None


def load_scenario(path: str | Path, sets: list[str] = ()) -> Scenario:
    """Read and validate a scenario file (what ``postcrash run`` and ``postcrash check`` do).

    Args:
        path: The scenario file (TOML); relative file names in it are relative to it.
        sets: ``section.key=value`` overrides, as ``--set`` gives them.

    Returns:
        The validated scenario.

    Raises:
        postcrash.errors.InputError: Naming the file, the key, the value and what was
            expected.
    """
    path = Path(path)
    data = read_toml(path)
    data.setdefault("name", path.stem)
    apply_sets(data, list(sets), str(path))
    return validate(data, str(path), bool(sets), base=path.parent)


def from_keywords(keywords: dict[str, Any], source: str, base: Path = Path("."),
                  **context: Any) -> Scenario:
    """A scenario from a plugin call's keyword arguments (``attach``, ``CollisionInjection``):
    the same names, defaults and validation as a scenario file, top-level keys as they are and
    sections as dicts. ``context`` carries what the running host fixes (its step length, say)
    to the checks."""
    return validate(dict(keywords), source, base=base, context=context)


def validate(data: dict, source: str, with_sets: bool = False,
             base: Path = Path("."), context: dict[str, Any] | None = None) -> Scenario:
    """Validate a scenario's data; relative file paths in it are relative to ``base``."""
    try:
        return Scenario.model_validate(data, context={"base": str(base), **(context or {})})
    except ValidationError as e:
        where = f"{source} (with --set)" if with_sets else source
        raise InputError(_describe(e.errors()[0], where)) from None


def _describe(err: dict, source: str) -> str:
    # A union's branch names itself in the location ("CollisionSection", "list[...]"): drop it.
    loc: list[str] = []
    for part in err["loc"]:
        if isinstance(part, int):
            loc[-1] += f"[{part}]"
        elif not (part.endswith("Section") or part.startswith(("list[", "function-"))):
            loc.append(part)
    if err["type"] == "value_error":
        # Our own checks: "key|value|expected", the key relative to the section that raised.
        key, value, expected = err["msg"].removeprefix("Value error, ").split("|", 2)
        return f"{source}: {'.'.join([*loc, key] if key else loc)} = {value}: expected {expected}"
    key = ".".join(loc)
    if err["type"] == "extra_forbidden":
        section = _section_model(loc[:-1])
        allowed = ", ".join(section.model_fields)
        return f"{source}: {key}: unknown key; expected one of: {allowed}"
    if err["type"] == "missing":
        return f"{source}: {key}: missing; expected a value"
    return f"{source}: {key} = {_show(err.get('input'))}: expected {_expected(err)}"


def _section_model(loc: list[str]) -> type[BaseModel]:
    model: type[BaseModel] = Scenario
    for part in loc:
        annotation = model.model_fields[part.split("[")[0]].annotation
        # A section may be optional or a list of sections: take the section class.
        candidates = [annotation, *typing.get_args(annotation)]
        candidates += [a for c in list(candidates) for a in typing.get_args(c)]
        model = next(c for c in candidates
                     if isinstance(c, type) and issubclass(c, BaseModel))
    return model


def _expected(err: dict) -> str:
    ctx = err.get("ctx", {})
    kind = err["type"]
    if kind == "greater_than":
        return f"a number > {ctx['gt']}"
    if kind == "greater_than_equal":
        return f"a number >= {ctx['ge']}"
    if kind == "less_than_equal":
        return f"a number <= {ctx['le']}"
    if kind == "less_than":
        return f"a number < {ctx['lt']}"
    if kind == "finite_number":
        return "a finite number"
    if kind in ("float_type", "float_parsing"):
        return "a number"
    if kind in ("string_type",):
        return "a string"
    if kind == "literal_error":
        return f"one of {ctx['expected']}"
    if kind == "model_type":
        return "a section (a TOML table)"
    return err["msg"]


def _show(value: Any) -> str:
    return repr(value) if isinstance(value, str) else str(value)
