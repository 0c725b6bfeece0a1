"""Attributes of a package imported when first asked for (PEP 562), so that what needs JAX is
imported only by a process that uses it: ``import jax`` is most of a numba run's start-up."""

from __future__ import annotations

import importlib
import sys

__all__ = ["lazy_attributes"]


def lazy_attributes(package: str, names: dict[str, str]):
    """``(__getattr__, __dir__)`` for the package ``package``: each key of ``names`` is the
    attribute of that name of the module ``names[key]`` (relative to the package), or that
    module itself where it has the attribute's name, imported on first use."""

    def __getattr__(name: str):
        if name not in names:
            raise AttributeError(f"module {package!r} has no attribute {name!r}")
        module = importlib.import_module(names[name], package)
        value = module if module.__name__.rpartition(".")[2] == name else getattr(module, name)
        setattr(sys.modules[package], name, value)
        return value

    def __dir__():
        return sorted(set(vars(sys.modules[package])) | set(names))

    return __getattr__, __dir__
