"""Lazy public APIs of the subpackages (PEP 562): ``import bulletdrive.x`` stays light, and a name of the
package's ``_API`` table is imported from its module on first use. Standard library only."""
from __future__ import annotations

import importlib
from collections.abc import Callable
from typing import Any


def lazy_getattr(package: str, api: dict[str, str]) -> Callable[[str], Any]:
    """A module ``__getattr__`` for ``package`` that returns ``name`` from the module ``api[name]`` (a
    submodule of ``package``, or an absolute module name starting with ``bulletdrive.``); other names are an
    :class:`AttributeError`, as for any module."""

    def __getattr__(name: str) -> Any:
        if name in api:
            mod = api[name] if api[name].startswith("bulletdrive.") else f"{package}.{api[name]}"
            return getattr(importlib.import_module(mod), name)
        raise AttributeError(f"module {package!r} has no attribute {name!r}")

    return __getattr__
