"""Command-line options made from a config dataclass: one typer option per field, its help the field's docstring.

A command declares only what is its own (the input, the output, choices that are not settings) and takes the
config as one parameter; :func:`with_config` adds an option for every field, builds the dataclass from them and
passes it. The dataclass stays the one place where a setting, its default and its help are written.
"""

from __future__ import annotations

import ast
import dataclasses
import functools
import inspect
import re
import textwrap
import types
import typing
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Callable, Optional

import typer

_UNSET = object()


@dataclass(frozen=True)
class Flag:
    """How one field appears on the command line, where the default (``--field-name``, the docstring) will not do.

    Attributes:
        names: the option's declarations, e.g. ``("--output", "-o")`` or ``("--drop-on-planes/--keep-on-planes",)``.
        help: replaces the docstring.
        path: the field holds a path as a string: the option takes a ``Path`` and passes ``str(path)``.
        parse: the option takes text and passes ``parse(text)`` (e.g. ``"66,24,141"`` → ``(66, 24, 141)``); it
            raises ``NerftwinError`` on text it cannot read.
        default: the command line's default where it is not the dataclass's (the Python API keeps its own).
    """

    names: tuple[str, ...] = ()
    help: str | None = None
    path: bool = False
    parse: Callable[[str], Any] | None = None
    default: Any = _UNSET


@functools.lru_cache(maxsize=None)
def _class_body(cls: type) -> tuple[list[str], list[ast.stmt]]:
    """The source lines of a class (dedented) and the statements of its body; nothing when the source is not at hand."""
    try:
        lines = textwrap.dedent(inspect.getsource(cls)).splitlines()
    except (OSError, TypeError):
        return [], []
    return lines, ast.parse("\n".join(lines)).body[0].body  # type: ignore[attr-defined]


def field_docs(cls: type) -> dict[str, str]:
    """The docstring of every field of a dataclass (the string literal right after it), by name; bases' first.

    Returns:
        {field name: docstring with its lines joined}; fields without one are absent.
    """
    docs: dict[str, str] = {}
    for klass in reversed(cls.__mro__):
        if not dataclasses.is_dataclass(klass) or klass is object:
            continue
        _, body = _class_body(klass)
        for node, following in zip(body, body[1:]):
            if (
                isinstance(node, ast.AnnAssign)
                and isinstance(node.target, ast.Name)
                and isinstance(following, ast.Expr)
                and isinstance(following.value, ast.Constant)
                and isinstance(following.value.value, str)
            ):
                docs[node.target.id] = " ".join(inspect.cleandoc(following.value.value).split())
    return docs


def field_sections(cls: type) -> dict[str, str]:
    """The section of every field of a dataclass: the text of the last ``# comment`` line above it in the class body
    (``# frames``, ``# poses``, ...), by name; fields before any such line are absent."""
    lines, body = _class_body(cls)
    indent = next((len(lines[n.lineno - 1]) - len(lines[n.lineno - 1].lstrip()) for n in body), 4)
    sections: dict[str, str] = {}
    for node in body:
        if not (isinstance(node, ast.AnnAssign) and isinstance(node.target, ast.Name)):
            continue
        for line in reversed(lines[: node.lineno - 1]):
            stripped = line.strip()
            if stripped.startswith("# ") and len(line) - len(line.lstrip()) == indent:
                sections[node.target.id] = stripped[2:]
                break
    return sections


def _option_type(annotation: Any) -> tuple[Any, bool]:
    """(the type typer sees, whether None is allowed) for a field's resolved annotation."""
    origin = typing.get_origin(annotation)
    if origin in (typing.Union, types.UnionType):
        args = [a for a in typing.get_args(annotation) if a is not type(None)]
        if len(args) != 1:
            raise TypeError(f"a config field may be one type or None, not {annotation}")
        return args[0], True
    return annotation, False


def _as_help(doc: str, options: dict[str, str]) -> str:
    """A field docstring as option help: ````name```` of a field becomes its option (``options[name]``), other
    ````code```` plain."""

    def option(match: re.Match[str]) -> str:
        word = match.group(1)
        return options.get(word, word)

    return re.sub(r"``([^`]+)``", option, doc)


def config_parameters(
    cls: type,
    flags: dict[str, Flag] | None = None,
    exclude: tuple[str, ...] = (),
    prefix: str = "",
    panel: str | None = None,
) -> list[inspect.Parameter]:
    """Keyword-only parameters, each with a ``typer.Option`` default, for the fields of dataclass ``cls``; each is
    named ``prefix + field`` (``prefix="view_"``: field ``port`` is ``--view-port``) and shown in the help under its
    section's heading, else under ``panel``.

    Raises:
        TypeError: a field has no default, or ``flags`` / ``exclude`` name a field ``cls`` does not have.
    """
    flags = flags or {}
    fields = {f.name: f for f in dataclasses.fields(cls)}
    unknown = (set(flags) | set(exclude)) - set(fields)
    if unknown:
        raise TypeError(f"{cls.__name__} has no field {', '.join(sorted(unknown))}")
    hints = typing.get_type_hints(cls)
    docs, sections = field_docs(cls), field_sections(cls)
    declared = {name: flags[name].names for name in flags if flags[name].names}
    options = {
        name: declared[name][0].split("/")[0] if name in declared else f"--{(prefix + name).replace('_', '-')}"
        for name in fields
    }
    parameters = []
    for name, field in fields.items():
        if name in exclude:
            continue
        if field.default is dataclasses.MISSING:
            raise TypeError(f"{cls.__name__}.{name} has no default; a command line option needs one")
        flag = flags.get(name, Flag())
        kind, optional = _option_type(hints[name])
        if flag.path:
            kind = Path
        elif flag.parse is not None:
            kind = str
        annotation = Optional[kind] if optional else kind
        text = flag.help or _as_help(docs.get(name, ""), options)
        default = field.default if flag.default is _UNSET else flag.default
        names = flag.names or ((options[name],) if prefix else ())
        option = typer.Option(default, *names, help=text, rich_help_panel=sections.get(name, panel))
        parameters.append(
            inspect.Parameter(prefix + name, inspect.Parameter.KEYWORD_ONLY, default=option, annotation=annotation)
        )
    return parameters


def with_config(
    cls: type,
    parameter: str = "config",
    flags: dict[str, Flag] | None = None,
    exclude: tuple[str, ...] = (),
    prefix: str = "",
    panel: str | None = None,
) -> Callable[[Callable[..., Any]], Callable[..., Any]]:
    """Decorate a typer command whose parameter ``parameter`` is a ``cls``: the command line gets an option per field
    (after the command's own options; ``exclude`` leaves fields at their defaults; ``prefix`` starts each option's
    name, for a second config beside the first; ``panel`` heads the help of fields outside any section), and the
    command is called with ``parameter=cls(**those options)``.
    Decorators stack: the inner one's options stay."""
    converters: dict[str, Callable[[Any], Any]] = {
        name: str if flag.path else flag.parse  # type: ignore[misc]
        for name, flag in (flags or {}).items()
        if flag.path or flag.parse is not None
    }

    def decorate(command: Callable[..., Any]) -> Callable[..., Any]:
        signature = inspect.signature(command)
        if parameter not in signature.parameters:
            raise TypeError(f"{command.__name__} has no parameter {parameter!r}")
        own = [p for p in signature.parameters.values() if p.name != parameter]
        added = config_parameters(cls, flags, exclude, prefix, panel)
        clash = {p.name for p in own} & {p.name for p in added}
        if clash:
            raise TypeError(f"{command.__name__}'s own parameters {', '.join(sorted(clash))} are also fields of {cls}")
        names = {p.name[len(prefix) :] for p in added}

        @functools.wraps(command)
        def wrapper(**kwargs: Any) -> Any:
            values = {name: kwargs.pop(prefix + name) for name in names}
            for name, convert in converters.items():
                if values[name] is not None:
                    values[name] = convert(values[name])
            return command(**kwargs, **{parameter: cls(**values)})

        hints = typing.get_type_hints(command) if not hasattr(command, "__signature__") else {}
        wrapper.__signature__ = signature.replace(  # type: ignore[attr-defined]
            parameters=[p.replace(annotation=hints.get(p.name, p.annotation)) for p in own] + added
        )
        wrapper.__annotations__ = {p.name: p.annotation for p in wrapper.__signature__.parameters.values()}
        del wrapper.__wrapped__  # typer reads the signature above, not the command's
        return wrapper

    return decorate
