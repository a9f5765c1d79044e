"""Simulation parameters from YAML, with Drake's ``yaml_load_typed`` (the schema is the dataclass).

Every simulation keeps its parameters in a dataclass with the source's defaults; a YAML file
overrides any subset of the fields, nested dataclasses as nested mappings. A key the schema does
not know is an error that names it (never silently ignored).

Two adaptations let Drake's loader read this project's dataclasses as they are written:

* modules using ``from __future__ import annotations`` store field types as strings, which
  ``yaml_load_typed`` cannot interpret: :func:`resolve_schema` replaces them, once, by the types
  ``typing.get_type_hints`` resolves (the same types, so nothing else changes);
* fixed-length tuples (``tuple[float, float, float]``) are not a YAML schema type; they are read
  as lists (``list[float]``), which every consumer here passes through ``np.asarray``.
"""

from __future__ import annotations

import dataclasses
import types
import typing
from pathlib import Path

from pydrake.common.yaml import yaml_dump_typed, yaml_load_typed

_RESOLVED: set[type] = set()


def _yaml_type(hint):
    origin = typing.get_origin(hint)
    args = typing.get_args(hint)
    if origin is tuple and args:
        return list[args[0]]
    if origin in (typing.Union, types.UnionType):
        mapped = tuple(_yaml_type(a) for a in args)
        return typing.Union[mapped]  # noqa: UP007 (built dynamically)
    if origin is list and args:
        return list[_yaml_type(args[0])]
    return hint


def resolve_schema(schema: type) -> type:
    """Makes ``schema`` (a dataclass) and the dataclasses it nests readable by ``yaml_load_typed``."""
    if schema in _RESOLVED or not dataclasses.is_dataclass(schema):
        return schema
    hints = typing.get_type_hints(schema)
    for field in dataclasses.fields(schema):
        field.type = _yaml_type(hints[field.name])
        for inner in (field.type, *typing.get_args(field.type)):
            if isinstance(inner, type) and dataclasses.is_dataclass(inner):
                resolve_schema(inner)
    _RESOLVED.add(schema)
    return schema


def loads_typed(text: str, schema: type, *, source: str = "<string>"):
    """An instance of ``schema`` from YAML text: defaults, overridden by the text's fields."""
    resolve_schema(schema)
    try:
        value = yaml_load_typed(schema=schema, data=text)
    except RuntimeError as err:
        raise ValueError(f"{source}: {err} (schema {schema.__name__})") from err
    # Field validation lives in __post_init__, which the loader bypasses for nested fields.
    _post_init_all(value)
    return value


def load_typed(path: Path, schema: type):
    """An instance of ``schema`` from the YAML file ``path``."""
    path = Path(path)
    if not path.is_file():
        raise ValueError(f"no configuration file at {path}")
    return loads_typed(path.read_text(), schema, source=str(path))


def dumps_typed(value) -> str:
    """YAML text of a dataclass instance (every field, so it round-trips)."""
    resolve_schema(type(value))
    return yaml_dump_typed(value)


def _post_init_all(value) -> None:
    if not dataclasses.is_dataclass(value):
        return
    for field in dataclasses.fields(value):
        _post_init_all(getattr(value, field.name))
    post_init = getattr(value, "__post_init__", None)
    if post_init is not None:
        post_init()
