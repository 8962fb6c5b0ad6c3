"""Package attributes that import their submodule on first use (PEP 562).

A package lists ``public name -> relative submodule`` and binds what :func:`lazy_exports` returns::

    __getattr__, __dir__ = lazy_exports(globals(), _WHERE, __all__)

so that importing the package (as ``palpate --version`` does) imports no numba.
"""

from importlib import import_module


def lazy_exports(namespace: dict, where: dict, public: list):
    """The ``(__getattr__, __dir__)`` pair of the package whose globals are ``namespace``.

    ``where`` maps each lazily loaded name to the submodule (relative, e.g. ``".runner"``) that
    defines it; the first access imports that submodule and keeps the value in ``namespace``.
    ``public`` is the package's ``__all__``, listed by ``dir()`` before any name has loaded.
    """
    package = namespace["__name__"]

    def __getattr__(name: str):
        if name in where:
            value = getattr(import_module(where[name], package), name)
            namespace[name] = value
            return value
        raise AttributeError(f"module {package!r} has no attribute {name!r}")

    def __dir__():
        return sorted(set(namespace) | set(public))

    return __getattr__, __dir__
