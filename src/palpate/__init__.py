"""palpate: block-diagram control in one numba-compiled loop, and autonomous exploration of compliant environments.

The import namespace is ``palpate.*``:

- :mod:`palpate.blocks`: the Block contract and the block library;
- :mod:`palpate.diagrams`: wiring, compiling, running and analysing diagrams;
- :mod:`palpate.plants`: simulated robot, tissue and force sensor.

In the repository these are the top-level folders ``blocks/``, ``diagrams/``
and ``plants/``; ``pyproject.toml`` maps them under this package, whose own
folder (``src/palpate``) holds only this file, so a Python started in the
repository root never mistakes the source tree for the installed package.
"""

__all__ = ["__version__"]


def __getattr__(name: str):
    """``__version__``, read from the installed package's metadata on first use (importlib.metadata
    takes about 0.1 s to import, which ``palpate --help`` should not pay)."""
    if name == "__version__":
        from importlib import metadata

        try:
            version = metadata.version("palpate")
        except metadata.PackageNotFoundError:  # imported from a source tree that was never installed
            version = "0+unknown"
        globals()["__version__"] = version
        return version
    raise AttributeError(f"module 'palpate' has no attribute {name!r}")
