"""The `cullreplant` command line: the top of the import graph, it may reach every package."""

__version__ = "0.1.0"
