"""Public names of a package that load on first use (PEP 562), for cheap imports.

Every ``__init__`` of dbnoil declares which module defines each of its public names;
:func:`lazy_exports` gives it the module ``__getattr__`` and ``__dir__`` that import
that module only when the name is first asked for, so that ``import dbnoil`` or
``import dbnoil.expert.gng`` never pulls in the rest of the package.
"""

from __future__ import annotations

import importlib
import sys
import warnings
from collections.abc import Callable, Mapping
from typing import Any

__all__ = ["lazy_exports"]


def lazy_exports(
    package: str,
    exports: Mapping[str, str],
    moved: Mapping[str, str] | None = None,
) -> tuple[Callable[[str], Any], Callable[[], list[str]]]:
    """``__getattr__`` and ``__dir__`` for ``package`` whose names are defined elsewhere.

    Parameters
    ----------
    package:
        The package's ``__name__``.
    exports:
        Public name -> the module that defines it (imported on first use, then the value
        is cached in the package's namespace).
    moved:
        Old public name of this package -> the module that defines it now: still
        served, with a :class:`DeprecationWarning` naming the new path.

    Returns
    -------
    (getattr, dir)
        To assign to the package's ``__getattr__`` and ``__dir__``.

    Examples
    --------
    >>> getattr_, dir_ = lazy_exports("mypkg", {"sqrt": "math"})
    >>> getattr_("sqrt")(4.0)
    2.0
    """
    moved = dict(moved or {})

    def __getattr__(name: str) -> Any:
        module = exports.get(name)
        if module is not None:
            value = getattr(importlib.import_module(module), name)
            namespace = sys.modules.get(package)
            if namespace is not None:
                setattr(namespace, name, value)
            return value
        if name in moved:
            warnings.warn(
                f"{package}.{name} moved to {moved[name]}.{name}; the old path goes in the "
                "next release",
                DeprecationWarning,
                stacklevel=2,
            )
            return getattr(importlib.import_module(moved[name]), name)
        raise AttributeError(f"module {package!r} has no attribute {name!r}")

    def __dir__() -> list[str]:
        namespace = sys.modules.get(package)
        here = set(vars(namespace)) if namespace is not None else set()
        return sorted(here | set(exports))

    return __getattr__, __dir__
