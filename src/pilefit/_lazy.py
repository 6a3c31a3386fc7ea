"""Names of a package imported on first use (PEP 562), so that a light submodule stays light."""

from __future__ import annotations

import importlib

__all__ = ["lazy_exports"]


def lazy_exports(package, where):
    """``__getattr__`` and ``__dir__`` for the package named ``package``.

    ``where``: {name: submodule} -- ``package.name`` is ``package.submodule.name``, imported
    on first use and then kept in the package's namespace.
    """
    module = importlib.import_module(package)

    def __getattr__(name):
        if name in where:
            value = getattr(importlib.import_module(f"{package}.{where[name]}"), name)
            setattr(module, name, value)  # imported once
            return value
        raise AttributeError(f"module {package!r} has no attribute {name!r}")

    def __dir__():
        return sorted(set(vars(module)) | set(where))

    return __getattr__, __dir__
