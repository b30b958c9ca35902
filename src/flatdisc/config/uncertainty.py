"""The ``[uncertainty]`` table: model–plant mismatch for ``flatdisc sweep``.

The controller keeps the nominal model of the config; the plant of sample i gets values
drawn from the distributions below:

    [uncertainty]
    seed = 1                      # optional; --seed / seed= overrides it; default 0
    input_delay = 1               # d ≥ 0 samples: the plant receives u[k − d] (u[0] for k < d)
    input_noise = [0.01, 0.0]     # std per input: the plant receives u[k − d] + w[k], w[k] ~ N(0, diag σ²)
    [uncertainty.parameters]      # by name from [parameters]
    b = { low = 0.5, high = 1.5 }                          # uniform on [low, high]
    m = { mean = 1.0, std = 0.1 }                          # normal
    k = { mean = 1.0, std = 0.2, low = 0.7, high = 1.3 }   # normal truncated to [low, high]
    c = 1.1                                                # a fixed value (a known mismatch)
    [uncertainty.initial_state]   # per state by name, and/or radius: uniform in initial_state ± radius
    radius = 0.05                 # a number or one per state (the states not named)
    x1 = { mean = 0.5, std = 0.01 }
    [uncertainty.initial_compensator]   # the same for the compensator states (default: initial_compensator)

Draws are a function of (seed, sample index) only, never of the batch or the chunk a sample
runs in: sample i's values come from ``default_rng(SeedSequence(seed, spawn_key=(i, 0)))``
in a fixed order (the parameters in the table's order, then the initial state, then the
compensator, entry by entry), and its input noise from the stream ``spawn_key=(i, 1)``
(steps × inputs normals, step by step). ``SeedSequence(seed).spawn`` gives the same streams.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from ..errors import ConfigError
from .reader import Reader, finite_number

UNIFORM, NORMAL, TRUNCATED, FIXED = "uniform", "normal", "truncated_normal", "fixed"


@dataclass(frozen=True)
class Distribution:
    """One scalar distribution: ``uniform`` on [low, high], ``normal`` (mean, std),
    ``truncated_normal`` (the normal conditioned on [low, high]) or ``fixed`` (mean)."""

    kind: str
    mean: float = 0.0
    std: float = 0.0
    low: float = -np.inf
    high: float = np.inf

    def draw(self, rng: np.random.Generator) -> float:
        """One value from ``rng`` (one uniform or normal variate, or none for fixed)."""
        if self.kind == FIXED:
            return self.mean
        if self.kind == UNIFORM:
            return float(rng.uniform(self.low, self.high))
        if self.kind == NORMAL:
            return float(self.mean + self.std * rng.standard_normal())
        return self._truncated(float(rng.uniform()))

    def _truncated(self, w: float) -> float:
        """The truncated normal by inversion: x = μ + σ Φ⁻¹(Φ(a) + w (Φ(b) − Φ(a))),
        a = (low − μ)/σ, b = (high − μ)/σ; computed on the side of the lower tail (both
        bounds above the mean: mirrored) so that Φ keeps its digits."""
        from scipy.special import ndtr, ndtri

        if self.std == 0.0:
            return self.mean
        a, b = (self.low - self.mean) / self.std, (self.high - self.mean) / self.std
        flip = a > 0
        if flip:
            a, b, w = -b, -a, 1.0 - w
        pa, pb = float(ndtr(a)), float(ndtr(b))
        q = float(ndtri(pa + w * (pb - pa)))
        q = min(max(q, a), b)  # rounding at the ends
        return float(self.mean + self.std * (-q if flip else q))

    @property
    def nominal(self) -> float:
        """The centre: the mean, or (low + high)/2 for a uniform."""
        return 0.5 * (self.low + self.high) if self.kind == UNIFORM else self.mean

    def to_dict(self) -> dict[str, Any]:
        if self.kind == FIXED:
            return {"kind": FIXED, "value": self.mean}
        if self.kind == UNIFORM:
            return {"kind": UNIFORM, "low": self.low, "high": self.high}
        if self.kind == NORMAL:
            return {"kind": NORMAL, "mean": self.mean, "std": self.std}
        return {"kind": TRUNCATED, "mean": self.mean, "std": self.std, "low": self.low, "high": self.high}


@dataclass(frozen=True)
class EntryBox:
    """The initial values of a block (the states, or the compensator states): per entry a
    :class:`Distribution`, or None for the nominal value ± ``radius[j]`` (uniform)."""

    entries: tuple[Distribution | None, ...]
    radius: tuple[float, ...]

    def to_dict(self, names: Sequence[str]) -> dict[str, Any]:
        return {
            "radius": list(self.radius),
            "entries": {n: d.to_dict() for n, d in zip(names, self.entries, strict=True) if d is not None},
        }


@dataclass(frozen=True)
class UncertaintySpec:
    """A parsed ``[uncertainty]`` table (see the module docstring)."""

    parameters: tuple[tuple[str, Distribution], ...] = ()
    initial_state: EntryBox | None = None
    initial_compensator: EntryBox | None = None
    input_delay: int = 0
    input_noise: tuple[float, ...] | None = None
    seed: int | None = None
    source: str = field(default="config", compare=False)

    @property
    def parameter_names(self) -> tuple[str, ...]:
        return tuple(n for n, _ in self.parameters)

    @property
    def noisy(self) -> bool:
        return self.input_noise is not None and any(s > 0 for s in self.input_noise)

    def to_dict(self, state_names: Sequence[str], comp_names: Sequence[str]) -> dict[str, Any]:
        return {
            "parameters": {n: d.to_dict() for n, d in self.parameters},
            "initial_state": None if self.initial_state is None else self.initial_state.to_dict(state_names),
            "initial_compensator": None
            if self.initial_compensator is None
            else self.initial_compensator.to_dict(comp_names),
            "input_delay": self.input_delay,
            "input_noise_std": None if self.input_noise is None else list(self.input_noise),
            "draws": "sample i: numpy default_rng(SeedSequence(seed, spawn_key=(i, 0))) for the parameters, "
            "initial state and compensator (in that order), spawn_key=(i, 1) for the input noise",
        }


def _distribution(tab: Reader, key: str) -> Distribution:
    """A distribution from ``key = number`` or ``key = { low, high }`` / ``{ mean, std }`` /
    ``{ mean, std, low, high }``."""
    value = tab.get(key)
    where = tab.where(key)
    if finite_number(value):
        return Distribution(FIXED, mean=float(value))
    if not isinstance(value, Mapping):
        raise ConfigError(
            f"{where}: expected a number or a table {{ low, high }} (uniform), {{ mean, std }} (normal) or "
            f"{{ mean, std, low, high }} (truncated normal), got {value!r:.80}"
        )
    keys = set(value)
    unknown = sorted(keys - {"low", "high", "mean", "std"})
    if unknown:
        raise ConfigError(f"{where}: unknown key {unknown[0]!r} (allowed: low, high, mean, std)")
    for k in sorted(keys):
        if not finite_number(value[k]):
            raise ConfigError(f"{where}: {k} must be a finite number, got {value[k]!r:.80}")
    v = {k: float(value[k]) for k in keys}
    if keys == {"low", "high"}:
        kind = UNIFORM
    elif keys == {"mean", "std"}:
        kind = NORMAL
    elif keys == {"mean", "std", "low", "high"}:
        kind = TRUNCATED
    else:
        raise ConfigError(
            f"{where}: keys {sorted(keys)} name no distribution: give low and high (uniform), mean and std "
            "(normal), or all four (truncated normal)"
        )
    if "std" in v and v["std"] < 0:
        raise ConfigError(f"{where}: std must be non-negative, got {v['std']:g}")
    if "low" in v and v["low"] > v["high"]:
        raise ConfigError(f"{where}: low {v['low']:g} exceeds high {v['high']:g}")
    if kind == TRUNCATED and v["std"] == 0 and not v["low"] <= v["mean"] <= v["high"]:
        raise ConfigError(f"{where}: std 0 puts every draw at the mean {v['mean']:g}, outside [low, high]")
    if kind == TRUNCATED and v["std"] > 0 and v["low"] == v["high"]:
        raise ConfigError(f"{where}: a truncated normal on the single point {v['low']:g}: give it as a number")
    return Distribution(kind, v.get("mean", 0.0), v.get("std", 0.0), v.get("low", -np.inf), v.get("high", np.inf))


def _box(tab: Reader | None, names: Sequence[str]) -> EntryBox | None:
    """``[uncertainty.initial_state]`` / ``initial_compensator``: entries by name, ``radius``."""
    if tab is None:
        return None
    tab.only("radius", *names)
    radius: tuple[float, ...] = (0.0,) * len(names)
    if "radius" in tab.data:
        value = tab.data["radius"]
        if isinstance(value, list):
            radius = tab.numbers("radius", length=len(names))
        else:
            radius = (tab.number("radius"),) * len(names)
        if any(r < 0 for r in radius):
            raise ConfigError(f"{tab.where('radius')}: must be non-negative, got {min(radius):g}")
    entries = tuple(_distribution(tab, n) if n in tab.data else None for n in names)
    return EntryBox(entries, radius)


def parse_uncertainty(
    tab: Reader | None,
    parameters: Mapping[str, float | None],
    states: Sequence[str],
    compensator_states: Sequence[str],
    inputs: Sequence[str],
) -> UncertaintySpec | None:
    """The ``[uncertainty]`` table (None where the config has none); a located
    :class:`ConfigError` for every malformed entry."""
    if tab is None:
        return None
    tab.only("seed", "parameters", "initial_state", "initial_compensator", "input_delay", "input_noise")
    seed = tab.get("seed", None)
    if seed is not None and (isinstance(seed, bool) or not isinstance(seed, int) or seed < 0):
        raise ConfigError(f"{tab.where('seed')}: expected a non-negative integer, got {seed!r:.80}")
    delay = tab.get("input_delay", 0)
    if isinstance(delay, bool) or not isinstance(delay, int) or delay < 0:
        raise ConfigError(f"{tab.where('input_delay')}: expected a non-negative integer (samples), got {delay!r:.80}")
    if delay > 10**6:
        raise ConfigError(f"{tab.where('input_delay')}: {delay:,} samples exceed the limit of 1,000,000")
    noise = None
    if "input_noise" in tab.data:
        noise = tab.numbers("input_noise", length=len(inputs))
        if any(s < 0 for s in noise):
            raise ConfigError(f"{tab.where('input_noise')}: std must be non-negative, got {min(noise):g}")
    params: list[tuple[str, Distribution]] = []
    ptab = tab.table("parameters", required=False)
    if ptab is not None:
        for name in ptab.data:
            if name not in parameters:
                known = ", ".join(parameters) or "none"
                raise ConfigError(f"{ptab.where(name)}: unknown parameter (the [parameters] are: {known})")
            if parameters[name] is None:
                raise ConfigError(
                    f"{ptab.where(name)}: the parameter is symbolic; a sweep needs a numeric nominal value"
                )
            params.append((name, _distribution(ptab, name)))
    return UncertaintySpec(
        parameters=tuple(params),
        initial_state=_box(tab.table("initial_state", required=False), states),
        initial_compensator=_box(tab.table("initial_compensator", required=False), compensator_states),
        input_delay=delay,
        input_noise=noise,
        seed=seed,
        source=tab.source,
    )


def sample_rng(seed: int, index: int, stream: int) -> np.random.Generator:
    """The generator of sample ``index``: stream 0 for the static draws, 1 for the noise."""
    return np.random.default_rng(np.random.SeedSequence(int(seed), spawn_key=(int(index), int(stream))))


def draw_static(
    spec: UncertaintySpec,
    seed: int,
    indices: Sequence[int],
    x_nominal: Sequence[float],
    y_nominal: Sequence[float],
    x_radius: float,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(p, x0, y0) of the samples ``indices``: p (B, q) in the order of
    ``spec.parameters``; x0 (B, n) from ``spec.initial_state`` (without it: uniform in
    x_nominal ± x_radius); y0 (B, r) from ``spec.initial_compensator`` (without it: y_nominal)."""
    q, n, r = len(spec.parameters), len(x_nominal), len(y_nominal)
    xbox = spec.initial_state or EntryBox((None,) * n, (float(x_radius),) * n)
    ybox = spec.initial_compensator or EntryBox((None,) * r, (0.0,) * r)
    dists = [d for _, d in spec.parameters]
    B = len(indices)
    p, x0, y0 = np.empty((B, q)), np.empty((B, n)), np.empty((B, r))
    for b, i in enumerate(indices):
        rng = sample_rng(seed, i, 0)
        for j, d in enumerate(dists):
            p[b, j] = d.draw(rng)
        for out, box, nom in ((x0, xbox, x_nominal), (y0, ybox, y_nominal)):
            for j, d in enumerate(box.entries):
                if d is not None:
                    out[b, j] = d.draw(rng)
                elif box.radius[j] > 0:
                    out[b, j] = nom[j] + box.radius[j] * rng.uniform(-1.0, 1.0)
                else:
                    out[b, j] = nom[j]
    return p, x0, y0


#: steps of input noise drawn at a time per sample (bounds the memory of a chunk's noise)
NOISE_BLOCK = 256


class NoiseStream:
    """The input noise w[k] (B, m) of the samples ``indices``, step by step:
    w[b, k, j] = σ_j ζ, ζ the standard normals of sample i's noise stream
    (:func:`sample_rng` (seed, i, 1)) in the order (k, j). Drawn :data:`NOISE_BLOCK` steps at
    a time (a Generator's normals drawn in blocks are the same sequence as drawn at once),
    so a chunk holds B × NOISE_BLOCK × m values whatever the horizon."""

    def __init__(self, std: Sequence[float], seed: int, indices: Sequence[int]) -> None:
        self.std = np.asarray(std, dtype=float)
        self.rngs = [sample_rng(seed, i, 1) for i in indices]
        self.start = 0
        self.block = np.zeros((len(self.rngs), 0, len(self.std)))

    def at(self, k: int) -> np.ndarray:
        """w[k] of every sample of the chunk, (B, m); steps are asked for in increasing order."""
        k = int(k)
        if k < self.start:
            raise ValueError(f"noise of step {k} asked after step {self.start}")  # pragma: no cover - loop order
        while k >= self.start + self.block.shape[1]:
            self.start += self.block.shape[1]
            m = len(self.std)
            self.block = np.stack([g.standard_normal((NOISE_BLOCK, m)) for g in self.rngs]) * self.std
        return self.block[:, k - self.start]


def draw_noise(spec: UncertaintySpec, seed: int, indices: Sequence[int], steps: int) -> NoiseStream | None:
    """The input noise of the samples ``indices`` (:class:`NoiseStream`; None without
    noise). ``steps`` is the horizon (the stream is drawn lazily)."""
    if not spec.noisy:
        return None
    return NoiseStream(spec.input_noise, seed, indices)
