"""Format options: one typed dataclass per format and role, and the one parser behind all of them.

Every reader and writer in :data:`animus3d_io.registry.FORMATS` names a frozen dataclass (a
subclass of :class:`FormatOptions`) whose fields are its options. The same parser turns both kinds
of input into typed values:

- strings from the command line (``animus3d convert a.ply b.ply --option ascii=false``), and
- Python values given to ``animus3d_io.save(asset, path, **options)`` or ``load(path, **options)``
  (strings are accepted there too and parsed the same way).

The field's type hint says how a value is read:

=============================  ==============================================================
``bool``                       ``True``/``False`` (or 0/1); text ``true/false``, ``yes/no``,
                               ``on/off``, ``1/0`` (any case). Any other string is an error,
                               never "truthy".
``int`` / ``float``            numbers (a bool is not one); text as Python writes them.
``str``                        any string.
``Literal["a", "b"]``          one of the choices; text matches case-insensitively.
``X | None``                   ``None``, or the text ``none`` (any case, or empty), also for ``str``.
``tuple[T, ...]``              a list or tuple; text is comma-separated (``0.1,0.5``).
a class, e.g. CoordinateFrame  an instance, or text its constructor accepts (``RDF``).
=============================  ==============================================================

An unknown key or a value that does not fit raises :class:`~animus3d_io.errors.OptionError` that
names the file, the format, the option and the bad value, and lists the valid options with their
types and defaults:

>>> from dataclasses import dataclass
>>> from typing import ClassVar
>>> @dataclass(frozen=True)
... class DemoWriteOptions(FormatOptions):
...     '''Attributes:
...         ascii: write text.
...     '''
...     FORMAT: ClassVar[str] = "Demo"
...     ROLE: ClassVar[str] = "writer"
...     ascii: bool = False
>>> DemoWriteOptions.parse({"ascii": "false"})
DemoWriteOptions(ascii=False)
>>> DemoWriteOptions.parse({"ascii": "maybe"}, path="o.demo")
Traceback (most recent call last):
...
animus3d_io.errors.OptionError: o.demo: value 'maybe': Demo option ascii: expected a boolean: true/false, \
yes/no, on/off or 1/0; valid Demo writer options: ascii (bool, default false)
"""

from __future__ import annotations

import dataclasses
import difflib
import functools
import inspect
import numbers
import os
import re
import types
import typing
from collections.abc import Mapping
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any, ClassVar, Literal, TypeVar, Union

from .errors import OptionError
from .frame import CoordinateFrame

T = TypeVar("T", bound="FormatOptions")

TRUE_WORDS = ("true", "yes", "on", "1")
FALSE_WORDS = ("false", "no", "off", "0")
NONE_WORDS = ("none", "")

_CLASS_NAMES: dict[type, tuple[str, str]] = {
    CoordinateFrame: ("frame", "a coordinate frame code such as RDF or RUB"),
}
"""Classes accepted as option types: (short name for listings, noun phrase for messages)."""


class _Bad(Exception):
    """Internal: a value does not fit a type.

    Args:
        reason: what was expected, e.g. ``"expected an integer"``.
        note: a detail shown in parentheses after it (the Python type given, a constructor's message).
    """

    def __init__(self, reason: str, note: str = "") -> None:
        super().__init__(reason, note)
        self.reason = reason
        self.note = note

    def __str__(self) -> str:
        return f"{self.reason} ({self.note})" if self.note else self.reason


OptionValueError = _Bad
"""What :func:`parse_value` raises for a value that does not fit its type (its ``str`` says why);
for callers that build their own located message, such as the trainer's prior configs."""


@dataclass(frozen=True)
class OptionSpec:
    """One option as ``animus3d formats`` and error messages show it.

    Attributes:
        name: the keyword (``sh_degree``).
        type: its type in short form (``bool``, ``int|none``, ``morph|flipbook``).
        default: its default as a user would type it (``false``, ``none``, ``morph``).
        doc: the description from the dataclass docstring (one line), or ``""``.
    """

    name: str
    type: str
    default: str
    doc: str

    def __str__(self) -> str:
        return f"{self.name} ({self.type}, default {self.default})"


class FormatOptions:
    """Base of the per-format option dataclasses (``PlyWriteOptions``, ``UsdWriteOptions`` …).

    A subclass is a frozen dataclass whose fields are the options, with type hints the parser
    understands (see the module docstring) and an ``Attributes:`` docstring section describing
    each. Constructing one directly runs every field through the same parser (so
    ``GltfWriteOptions(color_fallback="false")`` holds ``False``) and then :meth:`check`.

    Class attributes:
        FORMAT: the format's display name in messages (``"PLY"``, ``"glTF"``).
        ROLE: ``"reader"`` or ``"writer"``.
    """

    FORMAT: ClassVar[str] = "?"
    ROLE: ClassVar[str] = "writer"
    if TYPE_CHECKING:  # every subclass is a dataclass: what dataclasses.fields() asks of its argument
        __dataclass_fields__: ClassVar[dict[str, dataclasses.Field[Any]]]

    def __post_init__(self) -> None:
        hints = _hints(type(self))
        for f in dataclasses.fields(self):
            value = getattr(self, f.name)
            try:
                parsed = parse_value(hints[f.name], value)
            except _Bad as exc:
                raise bad_value(type(self), f.name, value, str(exc)) from None
            object.__setattr__(self, f.name, parsed)
        self.check()

    def check(self) -> None:
        """Constraints beyond each field's type (a range, a combination); raise :func:`bad_value`."""

    @classmethod
    def parse(cls: type[T], options: Mapping[str, Any], *, path: str | os.PathLike[str] | None = None) -> T:
        """The options from keyword arguments or ``--option`` strings; raises a located OptionError.

        Args:
            options: ``{name: value}``; values are Python values or strings to parse.
            path: the file being read or written, named at the start of error messages.
        """
        names = [f.name for f in dataclasses.fields(cls)]
        unknown = [k for k in options if k not in names]
        if unknown:
            given = "; ".join(f"{k}={options[k]!r}" for k in unknown)
            close = [m for k in unknown for m in difflib.get_close_matches(k, names, n=1)]
            hint = f"; did you mean {' or '.join(repr(m) for m in close)}?" if close else ""
            raise OptionError(
                f"unknown {cls.FORMAT} {cls.ROLE} option(s) {sorted(unknown)} ({given}{hint}); {valid_list(cls)}",
                path=path,
                format=cls.FORMAT,
                role=cls.ROLE,
                option=unknown[0],
                value=options[unknown[0]],
            )
        try:
            return cls(**options)  # __post_init__ parses every value
        except OptionError as exc:
            if path is None or exc.path is not None:
                raise
            raise exc.located(path) from None

    def as_kwargs(self) -> dict[str, Any]:
        """``{name: value}`` of every option (shallow, unlike :func:`dataclasses.asdict`)."""
        return {f.name: getattr(self, f.name) for f in dataclasses.fields(self)}

    @classmethod
    def specs(cls) -> list[OptionSpec]:
        """Every option's name, type, default and description, in field order."""
        hints = _hints(cls)
        docs = _attribute_docs(cls)
        out = []
        for f in dataclasses.fields(cls):
            default = f.default if f.default is not dataclasses.MISSING else None
            out.append(OptionSpec(f.name, type_name(hints[f.name]), format_value(default), docs.get(f.name, "")))
        return out


def bad_value(
    cls: type[FormatOptions], name: str, value: Any, reason: str, path: str | os.PathLike[str] | None = None
) -> OptionError:
    """The located error for option ``name`` of ``cls`` holding ``value``, which is wrong because ``reason``."""
    return OptionError(
        f"{cls.FORMAT} option {name}: {reason}; {valid_list(cls)}",
        path=path,
        format=cls.FORMAT,
        role=cls.ROLE,
        option=name,
        value=value,
        has_value=True,
    )


def valid_list(cls: type[FormatOptions]) -> str:
    """``valid PLY writer options: ascii (bool, default false)`` (or ``… takes no options``)."""
    specs = cls.specs()
    if not specs:
        return f"the {cls.FORMAT} {cls.ROLE} takes no options"
    return f"valid {cls.FORMAT} {cls.ROLE} options: " + ", ".join(str(s) for s in specs)


def parse_key_value(text: str) -> tuple[str, str]:
    """``"sh-degree = 2"`` → ``("sh_degree", "2")`` (the CLI's ``--option KEY=VALUE``).

    Raises:
        ValueError: no ``=`` or an empty key.
    """
    key, sep, value = text.partition("=")
    key = key.strip().replace("-", "_")
    if not sep or not key:
        raise ValueError(f"{text!r}: expected KEY=VALUE, e.g. ascii=true or animation=flipbook")
    return key, value.strip()


# ----------------------------------------------------------------------------------- the parser
def parse_value(tp: Any, value: Any) -> Any:
    """``value`` (a Python value or a string) as type ``tp``; raises ``_Bad`` with the reason."""
    origin = typing.get_origin(tp)
    if origin in (Union, types.UnionType):
        return _parse_union(typing.get_args(tp), value)
    if origin is Literal:
        return _parse_choice(typing.get_args(tp), value)
    if origin is tuple:
        return _parse_tuple(typing.get_args(tp), value)
    if tp is type(None):
        if value is None or (isinstance(value, str) and value.strip().lower() in NONE_WORDS):
            return None
        raise _Bad("expected none", _got(value))
    if tp is bool:
        return _parse_bool(value)
    if tp is int:
        return _parse_int(value)
    if tp is float:
        return _parse_float(value)
    if tp is str:
        if isinstance(value, str):
            return value
        raise _Bad("expected a string", _got(value))
    if inspect.isclass(tp):
        return _parse_class(tp, value)
    raise TypeError(f"option type {tp!r} is not supported by animus3d_io.options")  # a bug in a dataclass


def _is_numpy_bool(value: Any) -> bool:
    """``numpy.bool_`` (named ``numpy.bool`` in NumPy 2), recognised without importing numpy."""
    return type(value).__module__ == "numpy" and type(value).__name__ in ("bool", "bool_")


def _got(value: Any) -> str:
    return "" if isinstance(value, str) else f"got {type(value).__name__}"


def _parse_bool(value: Any) -> bool:
    if isinstance(value, str):
        low = value.strip().lower()
        if low in TRUE_WORDS:
            return True
        if low in FALSE_WORDS:
            return False
    elif isinstance(value, numbers.Integral) and value in (0, 1) or _is_numpy_bool(value):
        return bool(value)
    raise _Bad("expected a boolean: true/false, yes/no, on/off or 1/0", _got(value))


def _parse_int(value: Any) -> int:
    if isinstance(value, str):
        try:
            return int(value.strip())
        except ValueError:
            pass
    elif isinstance(value, numbers.Integral) and not isinstance(value, bool) and not _is_numpy_bool(value):
        return int(value)
    raise _Bad("expected an integer", _got(value))


def _parse_float(value: Any) -> float:
    if isinstance(value, str):
        try:
            return float(value.strip())
        except ValueError:
            pass
    elif isinstance(value, numbers.Real) and not isinstance(value, bool) and not _is_numpy_bool(value):
        return float(value)
    raise _Bad("expected a number", _got(value))


def _parse_choice(choices: tuple[Any, ...], value: Any) -> Any:
    for c in choices:
        if type(c) is type(value) and c == value:
            return c
    if isinstance(value, str):
        text = value.strip()
        for c in choices:
            if str(c) == text:
                return c
        folded = [c for c in choices if str(c).lower() == text.lower()]
        if len(folded) == 1:
            return folded[0]
    raise _Bad(f"must be one of {list(choices)}", _got(value))


def _parse_tuple(args: tuple[Any, ...], value: Any) -> tuple[Any, ...]:
    if isinstance(value, str):
        items: list[Any] = [] if not value.strip() else [v.strip() for v in value.split(",")]
    elif isinstance(value, (list, tuple)):
        items = list(value)
    else:
        raise _Bad(f"expected {_noun(types.GenericAlias(tuple, args))}", _got(value))
    variadic = len(args) == 2 and args[1] is Ellipsis
    kinds = [args[0]] * len(items) if variadic else list(args)
    if len(kinds) != len(items):
        raise _Bad(f"expected {len(kinds)} comma-separated values, got {len(items)}")
    out = []
    for i, (kind, item) in enumerate(zip(kinds, items)):
        try:
            out.append(parse_value(kind, item))
        except _Bad as exc:
            raise _Bad(f"item {i} ({item!r}): {exc.reason}", exc.note) from None
    return tuple(out)


def _parse_class(tp: type, value: Any) -> Any:
    if isinstance(value, tp):
        return value
    noun = _CLASS_NAMES.get(tp, (tp.__name__, f"a {tp.__name__}"))[1]
    if isinstance(value, str):
        try:
            return tp(value.strip())
        except (TypeError, ValueError) as exc:
            raise _Bad(f"expected {noun}", str(exc)) from None
    raise _Bad(f"expected {noun}", _got(value))


def _parse_union(args: tuple[Any, ...], value: Any) -> Any:
    if type(None) in args and (value is None or (isinstance(value, str) and value.strip().lower() in NONE_WORDS)):
        return None
    failures: list[_Bad] = []
    for alt in args:
        try:
            return parse_value(alt, value)
        except _Bad as exc:
            failures.append(exc)
    if len(args) == 2 and type(None) in args:  # the usual `X | None`: X's own reason, plus "or none"
        inner = failures[1 if args[0] is type(None) else 0]
        raise _Bad(inner.reason + " or none", inner.note)
    raise _Bad("expected " + " or ".join(_noun(a) for a in args), _got(value))


# ----------------------------------------------------------------------------------- describing
def _noun(tp: Any) -> str:
    """A phrase for messages: ``an integer``, ``one of ['Y', 'Z']``, ``none``."""
    origin = typing.get_origin(tp)
    if origin in (Union, types.UnionType):
        return " or ".join(_noun(a) for a in typing.get_args(tp))
    if origin is Literal:
        choices = typing.get_args(tp)
        return repr(choices[0]) if len(choices) == 1 else f"one of {list(choices)}"
    if origin is tuple:
        args = typing.get_args(tp)
        item = args[0] if len(args) == 2 and args[1] is Ellipsis else None
        return f"a comma-separated list, each item {_noun(item)}" if item is not None else f"{len(args)} values"
    names = {type(None): "none", bool: "true or false", int: "an integer", float: "a number", str: "a string"}
    if tp in names:
        return names[tp]
    return _CLASS_NAMES.get(tp, (getattr(tp, "__name__", str(tp)), f"a {getattr(tp, '__name__', tp)}"))[1]


def type_name(tp: Any) -> str:
    """The short type of a listing: ``bool``, ``int|none``, ``morph|flipbook``, ``float,…``."""
    origin = typing.get_origin(tp)
    if origin in (Union, types.UnionType):
        return "|".join(type_name(a) for a in typing.get_args(tp))
    if origin is Literal:
        return "|".join(str(c) for c in typing.get_args(tp))
    if origin is tuple:
        args = typing.get_args(tp)
        if len(args) == 2 and args[1] is Ellipsis:
            return f"{type_name(args[0])},…"
        return ",".join(type_name(a) for a in args)
    if tp is type(None):
        return "none"
    if tp in _CLASS_NAMES:
        return _CLASS_NAMES[tp][0]
    return getattr(tp, "__name__", str(tp))


def format_value(value: Any) -> str:
    """A value as a user would type it: ``false``, ``none``, ``morph``, ``0.1,0.5``, ``RDF``."""
    if value is None:
        return "none"
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, (tuple, list)):
        return ",".join(format_value(v) for v in value)
    return str(value)


def _hints(cls: type) -> dict[str, Any]:
    """The resolved type hints of an options class (annotations are strings under ``from __future__``)."""
    # a plain ``type`` here: mypy does not see ``type[X]`` as Hashable (python/mypy#11470)
    return _cached_hints(cls)


@functools.cache
def _cached_hints(cls: type) -> dict[str, Any]:
    return typing.get_type_hints(cls)


def _attribute_docs(cls: type) -> dict[str, str]:
    """``{name: one-line description}`` from the ``Attributes:`` section of a Google-style docstring."""
    doc = inspect.getdoc(cls) or ""
    out: dict[str, str] = {}
    in_section = False
    current: str | None = None
    indent = None
    for line in doc.splitlines():
        if not line.strip():
            continue
        if re.match(r"^Attributes:\s*$", line):
            in_section, current = True, None
            continue
        if not in_section:
            continue
        if not line.startswith(" "):  # the next section, or prose after it
            in_section = False
            continue
        width = len(line) - len(line.lstrip())
        match = re.match(r"^\s+(\w+)(?: \([^)]*\))?: (.*)$", line)
        if match and (indent is None or width <= indent):
            indent, current = width, match.group(1)
            out[current] = match.group(2).strip()
        elif current is not None:
            out[current] += " " + line.strip()
    return out
