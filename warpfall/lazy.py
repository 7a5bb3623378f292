"""Package names that load from their submodules on first use (PEP 562).

A package's ``__init__`` lists which submodule holds each public name; importing the package then
costs nothing, and ``package.name`` or ``from package import name`` imports that one submodule.
Command lines use this to answer ``--help`` before torch or the simulator is loaded.
"""

from __future__ import annotations

import importlib
from collections.abc import Callable, Mapping


def lazy_names(
    package: str, where: Mapping[str, tuple[str, ...]]
) -> tuple[Callable[[str], object], list[str]]:
    """``(__getattr__, __all__)`` for ``package``, whose submodule ``m`` holds the names ``where[m]``."""
    module_of = {name: module for module, names in where.items() for name in names}

    def __getattr__(name: str) -> object:
        if name in module_of:
            return getattr(importlib.import_module(f"{package}.{module_of[name]}"), name)
        raise AttributeError(f"module {package!r} has no attribute {name!r}")

    return __getattr__, sorted(module_of)
