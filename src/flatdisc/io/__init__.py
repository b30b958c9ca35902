"""Input/output at the bottom of the layers: atomic file writing (JSON, CSV), progress
on stderr and a small TOML writer. Depends only on :mod:`flatdisc.errors`."""
