"""Old module paths kept for one release (0.2) as thin re-exports of the new ones."""

from __future__ import annotations

import warnings
from collections.abc import Callable
from types import ModuleType
from typing import Any

__all__ = ["forward"]


def forward(old: str, modules: tuple[ModuleType, ...]) -> tuple[list[str], Callable[[str], Any]]:
    """``(__all__, __getattr__)`` for the deprecated module ``old``, handing out the public
    names of ``modules``; warns once, with a ``DeprecationWarning`` pointing at the importer."""
    names = [name for m in modules for name in m.__all__]
    new = " and ".join(m.__name__ for m in modules)

    def __getattr__(name: str) -> Any:
        for m in modules:
            if name in m.__all__:
                return getattr(m, name)
        raise AttributeError(f"module {old!r} has no attribute {name!r}")

    # stacklevel 3: past this function and the deprecated module, to the line that imported it
    warnings.warn(f"{old} is deprecated and will be removed after 0.2; import from {new} instead.",
                  DeprecationWarning, stacklevel=3)
    return names, __getattr__
