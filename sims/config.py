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
import re
import types
import typing
from pathlib import Path

import yaml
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


# ------------------------------------------------------------------------------------------------
# Layered loading for the command line: defaults -> --config FILE -> --set TEXT -> flags
# ------------------------------------------------------------------------------------------------


def _line(node) -> int:
    return node.start_mark.line + 1


def parse_mapping(text: str, source: str) -> yaml.MappingNode | None:
    """The YAML ``text`` as a node tree, checked to be a mapping; None if it holds nothing.

    Every failure is one line naming ``source`` and the line (a syntax error, a scalar or list
    where the mapping of fields belongs)."""
    try:
        node = yaml.compose(text, Loader=yaml.SafeLoader)
    except yaml.MarkedYAMLError as err:
        mark = err.problem_mark or err.context_mark
        where = f"line {mark.line + 1}, column {mark.column + 1}" if mark else "?"
        raise ValueError(f"{source}: {where}: not valid YAML ({err.problem or err})") from None
    except yaml.YAMLError as err:  # e.g. control characters in binary data
        raise ValueError(f"{source}: not valid YAML ({str(err).splitlines()[0]})") from None
    if node is None:
        return None
    if not isinstance(node, yaml.MappingNode):
        kind = "a list" if isinstance(node, yaml.SequenceNode) else f"the scalar {node.value!r}"
        raise ValueError(
            f"{source}: line {_line(node)}: holds {kind}; expected a mapping of fields "
            "(key: value lines)"
        )
    return node


def _type_name(hint) -> str:
    return getattr(hint, "__name__", None) or str(hint).replace("typing.", "")


def _check_node(node, hint, path: str, source: str) -> None:
    """Checks the shape and the scalar types of ``node`` against the schema ``hint`` (a YAML
    type after :func:`resolve_schema`), naming the file, the line and the dotted key."""
    origin, args = typing.get_origin(hint), typing.get_args(hint)
    where = f"{source}: line {_line(node)}: {path}"
    if origin in (typing.Union, types.UnionType):
        options = [a for a in args if a is not type(None)]
        if (
            isinstance(node, yaml.ScalarNode)
            and node.tag.endswith(":null")
            and len(options) < len(args)
        ):
            return
        errors = []
        for option in options:
            try:
                _check_node(node, option, path, source)
                return
            except ValueError as err:
                errors.append(str(err))
        raise ValueError(errors[0])
    if isinstance(hint, type) and dataclasses.is_dataclass(hint):
        if not isinstance(node, yaml.MappingNode):
            raise ValueError(f"{where}: expected a mapping of {hint.__name__} fields")
        fields = {f.name: f for f in dataclasses.fields(hint)}
        for key, value in node.value:
            name = key.value
            if name not in fields:
                raise ValueError(
                    f"{source}: line {_line(key)}: unknown key {path + '.' if path else ''}"
                    f"{name!r}; valid: {', '.join(fields)}"
                )
            _check_node(value, fields[name].type, f"{path}.{name}" if path else name, source)
        return
    if origin is list or hint is list:
        if not isinstance(node, yaml.SequenceNode):
            raise ValueError(f"{where}: expected a list, got {_describe(node)}")
        for i, item in enumerate(node.value):
            if args:
                _check_node(item, args[0], f"{path}[{i}]", source)
        return
    if origin is dict or hint is dict:
        if not isinstance(node, yaml.MappingNode):
            raise ValueError(f"{where}: expected a mapping, got {_describe(node)}")
        return
    if hint in (int, float, bool, str):
        if not isinstance(node, yaml.ScalarNode):
            raise ValueError(f"{where}: expected {hint.__name__}, got {_describe(node)}")
        value = yaml.safe_load(yaml.serialize(node))
        ok = {
            bool: isinstance(value, bool),
            int: isinstance(value, int) and not isinstance(value, bool),
            float: isinstance(value, int | float) and not isinstance(value, bool),
            str: isinstance(value, str),
        }[hint]
        if not ok:
            raise ValueError(f"{where}: {node.value!r} is not {_article(hint)}")


def _article(hint) -> str:
    return {int: "an integer", float: "a number", bool: "true or false", str: "a string"}[hint]


def _describe(node) -> str:
    if isinstance(node, yaml.MappingNode):
        return "a mapping"
    if isinstance(node, yaml.SequenceNode):
        return "a list"
    return repr(node.value)


def _post_init_path(value, path: str = "") -> None:
    """``__post_init__`` on every nested dataclass, innermost first; a ValueError names its key."""
    if not dataclasses.is_dataclass(value):
        return
    for field in dataclasses.fields(value):
        _post_init_path(getattr(value, field.name), f"{path}.{field.name}" if path else field.name)
    post_init = getattr(value, "__post_init__", None)
    if post_init is None:
        return
    try:
        post_init()
    except ValueError as err:
        # Name the nested key, unless the message already does (``hand.gain = ...``).
        named = not path or str(err).startswith(f"{path.rsplit('.', 1)[-1]}.")
        raise ValueError(str(err) if named else f"{path}: {err}") from None


def _line_of(node: yaml.MappingNode, path: str) -> int | None:
    """Line of the dotted ``path`` in ``node`` (as far as the file spells it), or None."""
    line = None
    for part in path.split(".") if path else []:
        if not isinstance(node, yaml.MappingNode):
            break
        match = next(((k, v) for k, v in node.value if k.value == part), None)
        if match is None:
            break
        line, node = _line(match[0]), match[1]
    return line


def load_layer(value, text: str, source: str, *, lines: bool = True):
    """``value`` (a dataclass instance) with the YAML ``text`` laid over it and validated.

    Errors are one line naming ``source``, the line (unless ``lines`` is False: text made from
    flags has no line the user wrote) and the key."""
    schema = resolve_schema(type(value))
    node = parse_mapping(text, source)
    if node is None:
        raise ValueError(
            f"{source}: empty; expected a mapping of {schema.__name__} fields (key: value lines)"
        )
    _check_node(node, schema, "", source)
    try:
        loaded = yaml_load_typed(schema=schema, data=text, defaults=value)
    except (RuntimeError, TypeError, AttributeError) as err:
        raise ValueError(f"{source}: {str(err).splitlines()[0]}") from None
    try:
        _post_init_path(loaded)
    except ValueError as err:
        # The key: the nested dataclass's path and the field its message starts with.
        path, _, message = str(err).partition(": ")
        if not message or not re.fullmatch(r"[\w.]+", path):
            path, message = "", str(err)
        field_name = re.split(r"[^\w.]", message.strip(), maxsplit=1)[0].split(".")[-1]
        line = _line_of(node, f"{path}.{field_name}" if path else field_name) if lines else None
        raise ValueError(f"{source}: {f'line {line}: ' if line else ''}{err}") from None
    return loaded


def read_config_file(path: Path) -> str:
    """The text of a ``--config`` file, or one line saying why it cannot be read."""
    path = Path(path)
    if not path.exists():
        raise ValueError(f"--config {path}: no such file")
    if not path.is_file():
        raise ValueError(f"--config {path}: not a regular file")
    try:
        data = path.read_bytes()
    except OSError as err:
        raise ValueError(f"--config {path}: cannot be read ({err.strerror})") from None
    if b"\0" in data:
        raise ValueError(f"--config {path}: binary data, not a YAML text file")
    try:
        return data.decode("utf-8")
    except UnicodeDecodeError as err:
        raise ValueError(
            f"--config {path}: byte {err.start} is not UTF-8 text (a binary file?)"
        ) from None


def nested_overlay(flags: dict[str, object]) -> dict:
    """``{"a.b": 1}`` -> ``{"a": {"b": 1}}``."""
    overlay: dict = {}
    for path, value in flags.items():
        *parents, leaf = path.split(".")
        target = overlay
        for part in parents:
            target = target.setdefault(part, {})
        target[leaf] = value
    return overlay


def load_params(
    schema: type,
    *,
    config: Path | None = None,
    sets: list[str] = (),
    flags: dict[str, tuple[str, object]] | None = None,
):
    """An instance of ``schema``: its defaults, then the ``--config`` file, then each ``--set``
    text, then the convenience flags (``{dotted.path: (flag as typed, value)}``), validated once
    at the end of each layer; an error names the file and line, the ``--set``, or the flag."""
    resolve_schema(schema)
    value = schema()
    if config is not None:
        value = load_layer(value, read_config_file(config), f"--config {config}")
    for text in sets:
        value = load_layer(value, text, f"--set {text!r}")
    flags = flags or {}
    if flags:
        overlay = {path: v for path, (_, v) in flags.items()}
        try:
            return load_layer(value, yaml.safe_dump(nested_overlay(overlay)), "flags", lines=False)
        except ValueError:
            pass  # find the flag responsible, and say it in its own words
        for path, (flag, v) in flags.items():
            try:
                load_layer(value, yaml.safe_dump(nested_overlay({path: v})), flag, lines=False)
            except ValueError as err:
                raise ValueError(str(err)) from None
        names = ", ".join(flag for flag, _ in flags.values())
        # Each flag alone is valid, together they are not: name them all.
        load_layer(value, yaml.safe_dump(nested_overlay(overlay)), names, lines=False)
    return value
