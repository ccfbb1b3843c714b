"""Lazy re-exports for the subpackages.

``from vansfem.vans import VANSSolver`` imports the solver (and dolfinx) only when the name is used, so
a dry DEM scene never pays for the fluid stack.
"""

from __future__ import annotations

import importlib
from collections.abc import Callable


def lazy_exports(package: str, exports: dict[str, str]) -> tuple[Callable, Callable]:
    """The module-level ``__getattr__`` and ``__dir__`` (PEP 562) of ``package``.

    Args:
        package: the package's ``__name__``.
        exports: public name → submodule (relative to ``package``) that defines it.
    """

    def __getattr__(name: str):
        try:
            module = exports[name]
        except KeyError:
            raise AttributeError(f"module {package!r} has no attribute {name!r}") from None
        return getattr(importlib.import_module(f"{package}.{module}"), name)

    def __dir__() -> list[str]:
        return sorted(exports)

    return __getattr__, __dir__
