"""Lazy exports for the layers' ``__init__`` modules (PEP 562): a layer names its public parts,
and each is imported from its module on first use, so importing a layer (for one name) does not
import the whole layer, nor rclpy where a direct-mode script does without it."""
import sys
from importlib import import_module


def lazy_exports(package: str, exports: dict[str, str]):
    """``(__getattr__, __dir__)`` for ``package``, whose name ``n`` lives in ``package.exports[n]``."""
    def __getattr__(name: str):
        module = exports.get(name)
        if module is None:
            raise AttributeError(f"module {package!r} has no attribute {name!r}")
        value = getattr(import_module(f"{package}.{module}"), name)
        setattr(sys.modules[package], name, value)      # the next use is a plain attribute
        return value

    def __dir__():
        return sorted(set(exports) | set(vars(sys.modules[package])))
    return __getattr__, __dir__
