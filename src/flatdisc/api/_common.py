"""What the API's functions and results share: a config given as a path or a loaded
:class:`~flatdisc.config.Problem`, the short ``repr``, progress lines on stderr."""

from __future__ import annotations

import os
import sys
import time
from pathlib import Path
from typing import TYPE_CHECKING, TextIO, Union

from ..errors import ConfigError
from ..examples_path import bundled_example

if TYPE_CHECKING:
    from ..config import Problem

Config = Union[str, os.PathLike, "Problem"]  # noqa: UP007 - "Problem" is imported only when used
"""A config file (path) or a problem already loaded with :func:`flatdisc.load`."""


def as_problem(config: Config | None, *, default_seed: bool = False) -> Problem:
    """The problem of ``config``: loaded when it is a path (``None``: the bundled seed
    example where the command has that default), as is when it is a :class:`Problem`."""
    from ..config import Problem, load  # not on import: a run from the cache never loads a config

    if isinstance(config, Problem):
        return config
    if config is None:
        if not default_seed:
            raise ConfigError("give a config file or a loaded Problem")
        config = bundled_example("seed")
    if not isinstance(config, (str, os.PathLike)):
        raise ConfigError(f"expected a config path or a Problem, got {type(config).__name__}")
    return load(Path(config))


class StatusLines:
    """Progress lines on stderr for a computation that takes a while: silent for the
    first ``delay`` seconds, then one line per step with the elapsed time."""

    def __init__(self, label: str, *, delay: float = 2.0, stream: TextIO | None = None) -> None:
        self.label = label
        self.delay = delay
        self.stream = stream if stream is not None else sys.stderr
        self.start = time.perf_counter()

    def __call__(self, line: str) -> None:
        elapsed = time.perf_counter() - self.start
        if elapsed >= self.delay:
            self.stream.write(f"{self.label}: {line} [{elapsed:.1f} s]\n")
            self.stream.flush()


def short(values, spec: str = ".3e") -> str:
    """A few numbers as 'a, b, c' (at most 6 shown)."""
    vals = [float(v) for v in values]
    text = ", ".join(format(v, spec) for v in vals[:6])
    return text + (", …" if len(vals) > 6 else "")


def head(kind: str, name: str, *lines: str) -> str:
    """The concise repr: '<flatdisc.Kind name>' then indented lines."""
    return "\n".join([f"<flatdisc.{kind} {name!r}>", *(f"  {line}" for line in lines if line)])


def held_inputs(u, samples: int, m: int):
    """The zero-order-hold inputs u[k] (K, m) as python-control's (m, samples) array: NaN in
    the columns no input is applied at (k = K, the last sample)."""
    import numpy as np

    out = np.full((samples, m), np.nan)
    out[: len(u)] = u
    return out.T


def time_response(result, *, output_labels, state_labels, input_labels, title: str, sysname: str, **extra):
    """A python-control ``TimeResponseData`` of a result's ``time``, ``outputs``, ``states``
    and ``inputs`` (copies, named signals; ``extra``: e.g. success, message); python-control
    is imported here."""
    from control import TimeResponseData

    return TimeResponseData(
        result.time.copy(),
        result.outputs.copy(),
        result.states.copy(),
        result.inputs.copy(),
        issiso=False,
        output_labels=output_labels,
        state_labels=state_labels,
        input_labels=input_labels,
        title=title,
        sysname=sysname,
        **extra,
    )
