"""Public names of a package loaded when first used (PEP 562): the package's ``__getattr__`` and ``__dir__``."""

from __future__ import annotations

import importlib
import importlib.util
from collections.abc import Callable
from typing import Any


def lazy_names(package: str, public: dict[str, str], listed: list[str]) -> tuple[Callable[[str], Any], Callable[[], list[str]]]:
    """``__getattr__`` and ``__dir__`` for ``package``: each name of ``public`` imported from its module on first use
    (and kept in the package's namespace), a subpackage or submodule as an attribute, ``listed`` (its ``__all__``)
    in ``dir()``."""
    namespace = importlib.import_module(package).__dict__

    def getattr_(name: str) -> Any:
        module = public.get(name)
        if module is not None:
            value = getattr(importlib.import_module(module), name)
            namespace[name] = value
            return value
        if not name.startswith("_") and importlib.util.find_spec(f"{package}.{name}") is not None:
            return importlib.import_module(f"{package}.{name}")
        raise AttributeError(f"module {package!r} has no attribute {name!r}")

    def dir_() -> list[str]:
        return sorted({*namespace, *listed})

    return getattr_, dir_
