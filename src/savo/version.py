"""The version of savo (also in pyproject.toml); a module of its own so that any layer can read it."""

__version__ = "0.1.0"
