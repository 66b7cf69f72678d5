"""The version of dqlqr, in a module of its own so that any module can read it without
importing the package's facade (:mod:`dqlqr`, which imports from every module)."""

__version__ = "0.1.0"
