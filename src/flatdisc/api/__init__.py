"""The Python API: one function per command, each returning a result object."""
