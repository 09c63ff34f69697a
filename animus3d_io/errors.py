"""Exceptions raised by animus3d_io.

Every error that concerns a file carries *where*: the file, the element or attribute, the index
and the offending value, so that a user can find the problem without a debugger.
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from typing import Any


class Animus3DError(Exception):
    """Base class of every error this library raises on purpose."""


def _fmt_value(value: Any) -> str:
    text = repr(value)
    return text if len(text) <= 80 else text[:77] + "..."


class FormatError(Animus3DError, ValueError):
    """A file that cannot be read (or an asset that cannot be written) as its format demands.

    The message reads like ``walk.ply: element 'vertex': row 12: property 'x': value nan: not finite``.
    """

    def __init__(
        self,
        message: str,
        *,
        path: str | os.PathLike[str] | None = None,
        element: str | None = None,
        index: int | None = None,
        attribute: str | None = None,
        value: Any = None,
        has_value: bool = False,
    ) -> None:
        self.path = None if path is None else str(path)
        self.element = element
        self.index = index
        self.attribute = attribute
        self.value = value
        self.reason = message
        parts = []
        if self.path is not None:
            parts.append(self.path)
        if element is not None:
            parts.append(f"element {element!r}")
        if index is not None:
            parts.append(f"row {index}")
        if attribute is not None:
            parts.append(f"property {attribute!r}")
        if has_value or value is not None:
            parts.append(f"value {_fmt_value(value)}")
        parts.append(message)
        super().__init__(": ".join(parts))


class OptionError(FormatError, TypeError):
    """An unknown or badly typed reader/writer option (``save(..., key=value)`` or ``--option KEY=VALUE``).

    A :class:`FormatError` (so a ``ValueError``) and also a ``TypeError``, which is what Python raises
    for an unexpected keyword argument and what the writers raised before, so either ``except`` works.

    Raised by :mod:`animus3d_io.options`. The message names the file, the format, the option and the
    bad value, and lists the valid options with their types and defaults, e.g.
    ``o.ply: value 'maybe': PLY option ascii: expected a boolean: …; valid PLY writer options: ascii
    (bool, default false)``.

    Attributes:
        format: the format's display name (``"PLY"``, ``"glTF"``).
        role: ``"reader"`` or ``"writer"``.
        option: the (first) offending option name.
        value: its value as given (also for an unknown option).

    Args:
        message: the sentence after the file (and ``value …:``, when ``has_value``).
        format: see Attributes.
        role: see Attributes.
        option: see Attributes.
        value: see Attributes.
        has_value: show ``value`` before the message (a bad value; an unknown option shows its own).
        path: the file being read or written, or None.
    """

    def __init__(
        self,
        message: str,
        *,
        format: str,
        role: str,
        option: str,
        value: Any = None,
        has_value: bool = False,
        path: str | os.PathLike[str] | None = None,
    ) -> None:
        super().__init__(message, path=path, value=value if has_value else None, has_value=has_value)
        self.value = value  # also an unknown option's value, which the message shows beside its name
        self.format = format
        self.role = role
        self.option = option
        self._has_value = has_value

    def located(self, path: str | os.PathLike[str]) -> OptionError:
        """The same error, naming ``path`` (for checks made before the file was known)."""
        return OptionError(
            self.reason,
            format=self.format,
            role=self.role,
            option=self.option,
            value=self.value,
            has_value=self._has_value,
            path=path,
        )


class UnknownFormatError(Animus3DError, ValueError):
    """No format in the table matches the file's bytes, its suffix or the requested name."""


class AcceleratorError(Animus3DError, ValueError):
    """An accelerator name that :mod:`animus3d_io.accel` does not know (from its API or ``$ANIMUS3D_ACCEL``)."""


class MissingDependencyError(Animus3DError, ImportError):
    """A format's library is not installed; the message names the pip extra that brings it."""


@dataclass(frozen=True)
class Problem:
    """One located finding of :func:`animus3d_io.validate`.

    Attributes:
        attribute: dotted name, e.g. ``"splats.quats"`` or ``"motion.offsets"``.
        index: the first offending index (a splat index, a frame index, or a tuple of both), or None.
        value: the offending value (a scalar or a short list), or None.
        message: what is wrong, as a sentence fragment.
        count: how many entries share this problem (the index is the first of them).
        severity: ``"error"`` or ``"warning"``.
    """

    attribute: str
    index: Any
    value: Any
    message: str
    count: int = 1
    severity: str = "error"

    def __str__(self) -> str:
        where = self.attribute
        if self.index is not None:
            where += f"[{self.index}]"
        more = f" ({self.count} entries in all)" if self.count > 1 else ""
        val = "" if self.value is None else f": value {_fmt_value(self.value)}"
        return f"{self.severity}: {where}{val}: {self.message}{more}"


class ValidationError(Animus3DError, ValueError):
    """An asset failed :func:`animus3d_io.validate`; ``problems`` lists every located finding."""

    def __init__(self, problems: list[Problem], source: str | None = None) -> None:
        self.problems = list(problems)
        self.source = source
        head = f"{source}: " if source else ""
        lines = [f"{head}{len(self.problems)} problem(s) found:"] + [f"  {p}" for p in self.problems]
        super().__init__("\n".join(lines))
