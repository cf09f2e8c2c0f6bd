"""Config dataclasses that document and check themselves, and the flags made from them.

One mechanism for every config of both packages (``potentials``' fit configs, the
benchmark's ``SACConfig`` and ``RunConfig``):

- **docs**: the string literal under a field is its doc (:func:`field_docs`), read by
  the docs and by ``--help``;
- **ranges**: a class lists the kind of each numeric field in ``RANGES`` (field ->
  a key of :data:`KINDS`) and calls :func:`check_config` in ``__post_init__``, so a bad
  value is one :class:`~confounded_envs.errors.UserError` line when the config is made;
- **flags**: :func:`add_field_flags` adds one ``--field-name`` flag a field, its help the
  field's doc, its ``type=`` the range's argparse type (the same mistake on the command
  line is one usage line), its default the field's; :class:`Flag` says where a command
  line differs (another flag name, choices, a switch).

Example:
    >>> import argparse
    >>> from confounded_envs.benchmark.config import SACConfig
    >>> p = argparse.ArgumentParser()
    >>> flags = add_field_flags(p, SACConfig, flags={"batch_size": Flag("--batch")})
    >>> flags["batch_size"], flags["q_lr"]
    ('--batch', '--q-lr')
    >>> p.parse_args(["--batch", "64"]).batch_size
    64
    >>> field_docs(SACConfig)["batch_size"]
    'minibatch size'
    >>> SACConfig(batch_size=0)
    Traceback (most recent call last):
    ...
    confounded_envs.errors.UserError: bad SACConfig: batch_size must be an integer > 0, got 0
    >>> help_text("the ``gamma`` of  the fit, 100%")
    'the gamma of the fit, 100%%'
"""

from __future__ import annotations

import argparse
import ast
import dataclasses
import inspect
import textwrap
import typing
from collections.abc import Callable, Collection, Mapping
from typing import Any

from confounded_envs.argparsing import (
    finite_float,
    fraction,
    nonnegative_float,
    nonnegative_int,
    positive_float,
    positive_int,
    rate,
    unit_interval,
)
from confounded_envs.errors import UserError, is_int, is_number

__all__ = [
    "KINDS",
    "Flag",
    "add_field_flags",
    "argtype",
    "check_config",
    "field_docs",
    "help_text",
    "literal_choices",
]


# kind -> (argparse type, what it means); the type also checks library values (as text).
KINDS: dict[str, tuple[Callable[[str], Any], str]] = {
    "positive_int": (positive_int, "an integer > 0"),
    "nonnegative_int": (nonnegative_int, "an integer >= 0"),
    "positive": (positive_float, "a finite number > 0"),
    "nonnegative": (nonnegative_float, "a finite number >= 0"),
    "finite": (finite_float, "a finite number"),
    "unit": (unit_interval, "a number in [0, 1]"),
    "rate": (rate, "a number in (0, 1]"),
    "fraction": (fraction, "a number in [0, 1)"),
}


def argtype(kind: str) -> Callable[[str], Any]:
    """The argparse ``type=`` of a field of this kind."""
    return KINDS[kind][0]


def _ok(kind: str, value: Any) -> bool:
    # The type here (a string "5" would parse); the range (and finiteness) by the argtype.
    if not (is_int(value) if kind.endswith("_int") else is_number(value)):
        return False
    try:
        argtype(kind)(str(value))
    except argparse.ArgumentTypeError:
        return False
    return True


_CHOICES: dict[type, dict[str, tuple[Any, ...]]] = {}  # every config's __post_init__ asks


def literal_choices(cls: type) -> dict[str, tuple[Any, ...]]:
    """The fields of dataclass ``cls`` annotated ``Literal[...]``, and their values
    (worked out once a class: its annotations do not change)."""
    if cls not in _CHOICES:
        hints = typing.get_type_hints(cls)
        _CHOICES[cls] = {
            f.name: typing.get_args(hints[f.name])
            for f in dataclasses.fields(cls)
            if typing.get_origin(hints[f.name]) is typing.Literal
        }
    return _CHOICES[cls]


def check_config(cfg: Any) -> None:
    """Raise :class:`UserError` naming every field of ``cfg`` outside its range.

    ``cfg`` is a dataclass with ``RANGES: ClassVar[dict[str, str]]`` (field -> kind of
    :data:`KINDS`); a field whose value is None (an optional setting) is not checked. A
    field annotated ``Literal[...]`` must be one of its values.
    """
    bad = []
    for f in dataclasses.fields(cfg):
        kind, value = cfg.RANGES.get(f.name), getattr(cfg, f.name)
        if kind is not None and value is not None and not _ok(kind, value):
            bad.append(f"{f.name} must be {KINDS[kind][1]}, got {value!r}")
    for name, allowed in literal_choices(type(cfg)).items():
        if getattr(cfg, name) not in allowed:
            bad.append(
                f"{name} must be one of {', '.join(map(repr, allowed))}, got {getattr(cfg, name)!r}"
            )
    if bad:
        raise UserError(f"bad {type(cfg).__name__}: " + "; ".join(bad))


def field_docs(cls: type) -> dict[str, str]:
    """Attribute docstrings of a dataclass (the string literal under each field)."""
    node = ast.parse(textwrap.dedent(inspect.getsource(cls))).body[0]
    if not isinstance(node, ast.ClassDef):  # a caller's bug: inspect found no class
        raise TypeError(f"field_docs needs a class, got {cls!r}")
    body = node.body
    docs = {}
    for a, b in zip(body, body[1:], strict=False):
        if (
            isinstance(a, ast.AnnAssign)
            and isinstance(a.target, ast.Name)
            and isinstance(b, ast.Expr)
            and isinstance(b.value, ast.Constant)
            and isinstance(b.value.value, str)
        ):
            docs[a.target.id] = b.value.value.strip()
    return docs


def help_text(doc: str) -> str:
    """A field doc as ``--help`` text: field docs are reST, help is plain text (one
    line, as argparse rewraps it), and argparse %-formats help strings."""
    return " ".join(doc.replace("``", "").replace("%", "%%").split())


class Flag:
    """How a field shows on a command line where it differs from the derived flag.

    Args:
        name: the option string (default ``--field-name``).
        more: text appended to the field's doc in ``--help`` (what only the CLI offers).
        kwargs: ``add_argument`` settings that replace the derived ones (``type``,
            ``default``, ``choices``, ``action``, ``metavar``).
    """

    def __init__(self, name: str | None = None, *, more: str = "", **kwargs: Any) -> None:
        self.name, self.more, self.kwargs = name, more, kwargs


def _default(f: dataclasses.Field[Any]) -> Any:
    if f.default is not dataclasses.MISSING:
        return f.default
    if f.default_factory is not dataclasses.MISSING:
        return f.default_factory()
    return None


def add_field_flags(
    p: argparse.ArgumentParser | argparse._ArgumentGroup,
    cls: type,
    *,
    skip: Collection[str] = (),
    flags: Mapping[str, Flag] | None = None,
) -> dict[str, str]:
    """One flag per field of dataclass ``cls`` (but those in ``skip``), in field order.

    Each flag stores into ``dest=<field name>``, so ``cls(**{f: getattr(args, f)})``
    makes the config. Its help is the field's doc (:func:`field_docs`), its ``type=``
    :func:`argtype` of the field's ``RANGES`` kind (else the default's type; none for a
    text field), its default the field's; a bool field is a ``--x/--no-x`` switch and a
    ``Literal[...]`` field takes its values as ``choices``.
    ``flags`` overrides any of these per field (:class:`Flag`).

    Returns:
        field name -> its option string.
    """
    docs, ranges, overrides = field_docs(cls), getattr(cls, "RANGES", {}), flags or {}
    choices = literal_choices(cls)
    added = {}
    for f in dataclasses.fields(cls):
        if f.name in skip:
            continue
        spec = overrides.get(f.name, Flag())
        name = spec.name or "--" + f.name.replace("_", "-")
        default = _default(f)
        doc = docs.get(f.name, f.name.replace("_", " "))
        kw: dict[str, Any] = {"default": default, "help": help_text(doc + spec.more)}
        if isinstance(default, bool):
            kw["action"] = argparse.BooleanOptionalAction
        elif f.name in ranges:  # the field's range (e.g. epochs > 0), as a usage error
            kw["type"] = argtype(ranges[f.name])
        elif default is not None and not isinstance(default, str):
            kw["type"] = type(default)
        if f.name in choices:
            kw["choices"] = list(choices[f.name])
        kw.update(spec.kwargs)
        shown = name.lstrip("-").replace("-", "_")
        if shown != f.name and not {"metavar", "choices", "action"} & kw.keys():
            kw["metavar"] = shown.upper()  # what argparse shows for a dest named as the flag
        p.add_argument(name, dest=f.name, **kw)
        added[f.name] = name
    return added
