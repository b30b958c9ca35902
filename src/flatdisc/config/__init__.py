"""Config files: reading TOML (:mod:`.reader`), the :class:`Problem` they declare
(:mod:`.problem`) and the loader (:mod:`.loader`: the schema, the certificate derived from
flat outputs alone when only those are given)."""

from .loader import from_dict, load
from .problem import Problem, SimulationSpec
from .reader import read_header, read_text, read_toml

__all__ = ["Problem", "SimulationSpec", "from_dict", "load", "read_header", "read_text", "read_toml"]
