"""Declared bounds of configuration fields, and the one function that checks them.

A configuration section (:mod:`dbnoil.config`) is a frozen dataclass whose every field
declares what it may hold once, beside its default, as a :class:`Bound` in the field's
metadata (``dt: float = bounded(0.5, Positive(MAX_DT, minimum=MIN_DT))``).
:class:`Section`'s ``__post_init__`` calls :func:`check_fields`, which checks and
normalizes every field against its bound (a :class:`~dbnoil.errors.ConfigError` naming
``section.field``), then the section's own checks between fields.

Numbers that do not fit a float (an integer of 400 digits in a float field) and
integers too long to print are refused with the same :class:`ConfigError`, never an
``OverflowError`` or ``ValueError``; booleans are never numbers.
"""

from __future__ import annotations

import abc
import dataclasses
import functools
import math
import numbers
import typing
from dataclasses import dataclass, field
from typing import Any, ClassVar

from dbnoil.errors import ConfigError

__all__ = [
    "MAX_COUNT",
    "MAX_LENGTH",
    "MAX_MAGNITUDE",
    "MAX_POINTS",
    "Bound",
    "Choice",
    "Disks",
    "Integer",
    "Number",
    "Numbers",
    "Pair",
    "Point",
    "Points",
    "Positive",
    "Section",
    "Unit",
    "bounded",
    "check_fields",
]

#: Counts that size only loops.
MAX_COUNT = 10**9
#: Lengths (units) and speeds (units/s).
MAX_LENGTH = 1e6
#: Every other real number.
MAX_MAGNITUDE = 1e12
#: ``world.extra_goals``, ``world.start_points``: at most this many points.
MAX_POINTS = 100_000
#: ``world.obstacles``: at most this many disks (every step of every episode tests each).
MAX_DISKS = 1_000


def _is_number(value: Any) -> bool:
    """A real number that is not a boolean (``True`` is not ``1`` here).

    Python and numpy ints and floats qualify (numpy's booleans are not
    :class:`numbers.Real`); strings, ``None`` and sequences do not.
    """
    return isinstance(value, numbers.Real) and not isinstance(value, bool)


def _show(value: Any) -> str:
    """``repr(value)``, safe and short: an integer too long to print is described instead."""
    if isinstance(value, numbers.Integral) and not isinstance(value, bool):
        v = int(value)
        if v.bit_length() > 128:
            digits = int(v.bit_length() * math.log10(2)) + 1
            return f"an integer of about {digits} digits"
    try:
        text = repr(value)
    except Exception:  # a repr that fails (or an int beyond Python's print limit)
        text = f"<{type(value).__name__}>"
    return text if len(text) <= 80 else text[:77] + "..."


def _describe(value: Any) -> str:
    return f"{_show(value)} ({type(value).__name__})"


def _to_float(name: str, value: Any, what: str) -> float:
    """``float(value)``, or a :class:`ConfigError` when it overflows or is not finite."""
    try:
        v = float(value)
    except (OverflowError, ValueError, TypeError) as exc:
        raise ConfigError(
            f"{name} must be {what}, got {_show(value)} (out of float range)"
        ) from exc
    if not math.isfinite(v):
        raise ConfigError(f"{name} must be {what}, got {_show(value)}")
    return v


def _g(x: float) -> str:
    return f"{x:g}"


def _number(name: str, value: Any, *, maximum: float = MAX_MAGNITUDE) -> float:
    """``value`` as a finite float with ``|value| <= maximum``, or a :class:`ConfigError`."""
    what = f"a finite number in [-{_g(maximum)}, {_g(maximum)}]"
    if not _is_number(value):
        raise ConfigError(f"{name} must be {what}, got {_describe(value)}")
    v = _to_float(name, value, what)
    if abs(v) > maximum:
        raise ConfigError(f"{name} must be {what}, got {_show(value)}")
    return v


def _positive(
    name: str,
    value: Any,
    *,
    allow_zero: bool = False,
    maximum: float = MAX_MAGNITUDE,
    minimum: float | None = None,
) -> float:
    """``value`` as a finite float ``> 0`` (``>= 0`` with ``allow_zero``), at most ``maximum``.

    ``minimum``: a positive lower bound instead (for values that divide).
    """
    if minimum is not None:
        bound = f"in [{_g(minimum)}, {_g(maximum)}]"
    else:
        bound = f"{'>= 0' if allow_zero else '> 0'} and <= {_g(maximum)}"
    what = f"a finite number {bound}"
    if not _is_number(value):
        raise ConfigError(f"{name} must be {what}, got {_describe(value)}")
    v = _to_float(name, value, what)
    if minimum is not None:
        ok = minimum <= v <= maximum
    else:
        ok = (v >= 0 if allow_zero else v > 0) and v <= maximum
    if not ok:
        raise ConfigError(f"{name} must be {what}, got {_show(value)}")
    return v


def _unit(name: str, value: Any) -> float:
    """``value`` as a float in ``[0, 1]``."""
    if not _is_number(value):
        raise ConfigError(f"{name} must be a number in [0, 1], got {_describe(value)}")
    v = _to_float(name, value, "a number in [0, 1]")
    if not 0 <= v <= 1:
        raise ConfigError(f"{name} must lie in [0, 1], got {_show(value)}")
    return v


def _integer(
    name: str, value: Any, *, minimum: int, maximum: int, none_means: str | None = None
) -> int:
    """``value`` as an int in ``[minimum, maximum]`` (booleans and floats are refused)."""
    what = f"an integer in [{minimum}, {maximum:,}]"
    if none_means is not None:
        what += f" or None ({none_means})"
    if not isinstance(value, numbers.Integral) or isinstance(value, bool):
        raise ConfigError(f"{name} must be {what}, got {_describe(value)}")
    v = int(value)
    if not minimum <= v <= maximum:
        raise ConfigError(f"{name} must be {what}, got {_show(v)}")
    return v


def _pair(name: str, value: Any, *, maximum: float = MAX_LENGTH) -> tuple[float, float]:
    """``value`` as a pair of finite floats (a list or tuple of two numbers)."""
    if type(value).__module__ == "numpy" and hasattr(value, "tolist"):
        value = value.tolist()  # a numpy array of 2 numbers
    if not isinstance(value, (list, tuple)):
        raise ConfigError(f"{name} must be a pair of numbers, got {_describe(value)}")
    if len(value) != 2:
        raise ConfigError(f"{name} must have 2 numbers, got {len(value)}: {_show(value)}")
    return (
        _number(f"{name}[0]", value[0], maximum=maximum),
        _number(f"{name}[1]", value[1], maximum=maximum),
    )


def _point(name: str, value: Any, dim: int, *, origin: bool = False) -> tuple[float, ...]:
    """``value`` as ``dim`` finite floats; ``None`` (or, with ``origin``, a zero point of
    another length) is the origin."""
    if value is None:
        return (0.0,) * dim
    if type(value).__module__ == "numpy" and hasattr(value, "tolist"):
        value = value.tolist()
    if not isinstance(value, (list, tuple)):
        raise ConfigError(f"{name} must be {dim} numbers, got {_describe(value)}")
    nums = tuple(_number(f"{name}[{i}]", v, maximum=MAX_LENGTH) for i, v in enumerate(value))
    if len(nums) != dim:
        if origin and all(v == 0 for v in nums):
            return (0.0,) * dim
        raise ConfigError(
            f"{name} must have {dim} numbers (world.dim = {dim}), got {len(nums)}: {_show(value)}"
        )
    return nums


def _points(name: str, value: Any, dim: int) -> tuple[tuple[float, ...], ...]:
    """``value`` as a tuple of points of ``dim`` finite floats each."""
    if type(value).__module__ == "numpy" and hasattr(value, "tolist"):
        value = value.tolist()
    if not isinstance(value, (list, tuple)):
        raise ConfigError(f"{name} must be a list of points, got {_describe(value)}")
    if len(value) > MAX_POINTS:
        raise ConfigError(f"{name} holds {len(value)} points; at most {MAX_POINTS}")
    return tuple(_point(f"{name}[{i}]", p, dim) for i, p in enumerate(value))


def _choice(name: str, value: Any, choices: tuple[str, ...]) -> str:
    """``value`` if it is one of the strings ``choices``."""
    if not isinstance(value, str) or value not in choices:
        known = ", ".join(repr(c) for c in choices[:-1]) + f" or {choices[-1]!r}"
        raise ConfigError(f"{name} must be {known}, got {_describe(value)}")
    return value


def _set(obj: Any, name: str, value: Any) -> None:
    object.__setattr__(obj, name, value)


# ---------------------------------------------------------------- the declared bounds
@dataclass(frozen=True)
class Bound(abc.ABC):
    """What one config field may hold; :meth:`check` returns the value it stands for.

    Each field of a section declares its bound once, next to its default
    (``dt: float = bounded(0.5, Positive(MAX_DT, minimum=MIN_DT))``), and one function,
    :func:`check_fields`, checks them all when the section is built. ``none_means``: the
    field may be ``None``, which means this (``None`` is then returned as it is).
    """

    none_means: str | None = field(default=None, kw_only=True)

    @abc.abstractmethod
    def check(self, name: str, value: Any, section: Any) -> Any:
        """``value`` as the field ``name`` of ``section`` holds it, or a :class:`ConfigError`."""


@dataclass(frozen=True)
class Number(Bound):
    """A finite real number of magnitude at most ``maximum``."""

    maximum: float = MAX_MAGNITUDE

    def check(self, name: str, value: Any, section: Any) -> Any:
        return _number(name, value, maximum=self.maximum)


@dataclass(frozen=True)
class Positive(Bound):
    """A finite number ``> 0`` (``>= 0`` with ``allow_zero``; ``>= minimum`` when given), at most
    ``maximum``."""

    maximum: float = MAX_MAGNITUDE
    minimum: float | None = None
    allow_zero: bool = False

    def check(self, name: str, value: Any, section: Any) -> Any:
        return _positive(
            name, value, allow_zero=self.allow_zero, maximum=self.maximum, minimum=self.minimum
        )


@dataclass(frozen=True)
class Unit(Bound):
    """A number in ``[0, 1]``."""

    def check(self, name: str, value: Any, section: Any) -> Any:
        return _unit(name, value)


@dataclass(frozen=True)
class Integer(Bound):
    """An integer in ``[minimum, maximum]`` (booleans and floats are refused)."""

    minimum: int = 0
    maximum: int = MAX_COUNT

    def check(self, name: str, value: Any, section: Any) -> Any:
        return _integer(
            name, value, minimum=self.minimum, maximum=self.maximum, none_means=self.none_means
        )


@dataclass(frozen=True)
class Choice(Bound):
    """One of the strings of the field's ``Literal[...]`` type."""

    def check(self, name: str, value: Any, section: Any) -> Any:
        return _choice(name, value, _literal_choices(type(section), name.rpartition(".")[2]))


@dataclass(frozen=True)
class Pair(Bound):
    """Two finite numbers of magnitude at most ``maximum``."""

    maximum: float = MAX_LENGTH

    def check(self, name: str, value: Any, section: Any) -> Any:
        return _pair(name, value, maximum=self.maximum)


@dataclass(frozen=True)
class Numbers(Bound):
    """At most ``max_count`` finite numbers of magnitude at most ``maximum`` (a list or tuple).

    ``lengths``, when given, lists the only counts allowed (``(0, 2)``: empty or a pair),
    and ``meaning`` says in the error what they are.
    """

    max_count: int = 3
    maximum: float = MAX_LENGTH
    lengths: tuple[int, ...] | None = None
    meaning: str = ""

    def check(self, name: str, value: Any, section: Any) -> Any:
        if type(value).__module__ == "numpy" and hasattr(value, "tolist"):
            value = value.tolist()
        if self.lengths is not None:
            if not isinstance(value, (list, tuple)) or len(value) not in self.lengths:
                counts = " or ".join("empty" if n == 0 else f"{n} numbers" for n in self.lengths)
                why = f" ({self.meaning})" if self.meaning else ""
                raise ConfigError(f"{name} must be {counts}{why}, got {_describe(value)}")
        elif not isinstance(value, (list, tuple)) or len(value) > self.max_count:
            raise ConfigError(
                f"{name} must be 0 to {self.max_count} numbers, got {_describe(value)}"
            )
        return tuple(
            _number(f"{name}[{i}]", v, maximum=self.maximum) for i, v in enumerate(value)
        )


@dataclass(frozen=True)
class Point(Bound):
    """``section.dim`` lengths; ``None`` (or, with ``origin``, a zero point of another length)
    is the origin."""

    origin: bool = False

    def check(self, name: str, value: Any, section: Any) -> Any:
        return _point(name, value, section.dim, origin=self.origin)


@dataclass(frozen=True)
class Points(Bound):
    """At most :data:`MAX_POINTS` points of ``section.dim`` lengths."""

    def check(self, name: str, value: Any, section: Any) -> Any:
        return _points(name, value, section.dim)


@dataclass(frozen=True)
class Disks(Points):
    """At most :data:`MAX_DISKS` disks (balls), each ``section.dim`` centre coordinates
    then a radius ``> 0`` (lengths)."""

    def check(self, name: str, value: Any, section: Any) -> Any:
        if type(value).__module__ == "numpy" and hasattr(value, "tolist"):
            value = value.tolist()
        if not isinstance(value, (list, tuple)):
            raise ConfigError(f"{name} must be a list of disks, got {_describe(value)}")
        if len(value) > MAX_DISKS:
            raise ConfigError(f"{name} holds {len(value)} disks; at most {MAX_DISKS}")
        dim = section.dim
        out = []
        for i, disk in enumerate(value):
            if type(disk).__module__ == "numpy" and hasattr(disk, "tolist"):
                disk = disk.tolist()
            if not isinstance(disk, (list, tuple)) or len(disk) != dim + 1:
                raise ConfigError(
                    f"{name}[{i}] must be {dim + 1} numbers (the centre's {dim} coordinates, "
                    f"then the radius), got {_describe(disk)}"
                )
            centre = _point(f"{name}[{i}]", disk[:dim], dim)
            radius = _positive(f"{name}[{i}] radius", disk[dim], maximum=MAX_LENGTH)
            out.append((*centre, radius))
        return tuple(out)


@dataclass(frozen=True)
class HalfSizes(Bound):
    """An arena's half side: one length ``> 0`` (a cube, a float) or ``section.dim`` lengths
    (a box, one per axis, a tuple; ``dim`` equal numbers become the one number)."""

    def check(self, name: str, value: Any, section: Any) -> Any:
        if type(value).__module__ == "numpy" and hasattr(value, "tolist"):
            value = value.tolist()  # a numpy scalar or array
        if not isinstance(value, (list, tuple)):
            return _positive(name, value, maximum=MAX_LENGTH)
        dim = section.dim
        if len(value) != dim:
            raise ConfigError(
                f"{name} must be one number (a cube) or {dim} numbers (a box, one per axis: "
                f"world.dim = {dim}), got {len(value)}: {_show(value)}"
            )
        halves = tuple(
            _positive(f"{name}[{i}]", v, maximum=MAX_LENGTH) for i, v in enumerate(value)
        )
        return halves[0] if all(h == halves[0] for h in halves) else halves


def bounded(default: Any, bound: Bound) -> Any:
    """A dataclass field with its default and its declared :class:`Bound`.

    Examples
    --------
    >>> @dataclass(frozen=True)
    ... class Arena(Section):
    ...     SECTION: ClassVar[str] = "arena"
    ...     size: float = bounded(25.0, Positive(MAX_LENGTH))
    >>> Arena(size=10).size
    10.0
    >>> Arena(size=-1)
    Traceback (most recent call last):
    ...
    dbnoil.errors.ConfigError: arena.size must be a finite number > 0 and <= 1e+06, got -1
    """
    return field(default=default, metadata={"bound": bound})


@functools.cache
def _literal_choices(cls: type, name: str) -> tuple[str, ...]:
    """The strings of the ``Literal[...]`` type of field ``name`` of ``cls``."""
    return tuple(typing.get_args(typing.get_type_hints(cls)[name]))


def check_fields(section: Any) -> None:
    """Check (and normalize) every field of a config section against its declared bound.

    Fields in declaration order, those whose bound depends on ``dim`` (points) last.
    Raises :class:`ConfigError` naming ``<section>.<field>``.
    """
    prefix = section.SECTION
    fields = sorted(
        dataclasses.fields(section), key=lambda f: isinstance(f.metadata["bound"], (Point, Points, HalfSizes))
    )
    for f in fields:
        bound: Bound = f.metadata["bound"]
        value = getattr(section, f.name)
        if value is None and bound.none_means is not None:
            continue
        _set(section, f.name, bound.check(f"{prefix}.{f.name}", value, section))


class Section:
    """A config section: its fields checked by :func:`check_fields`, then :meth:`_relations`."""

    SECTION: ClassVar[str]

    def __post_init__(self) -> None:
        check_fields(self)
        self._relations()

    def _relations(self) -> None:
        """Checks that involve several fields (none by default)."""
