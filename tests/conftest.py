"""Shared fixtures: the command line run in-process (``cli``), config files written to a
temporary folder (``write``), and the bundled examples and catalog systems, verified
once per session."""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path

import pytest

import flatdisc as fd
from flatdisc.cli import bundled_example, main
from flatdisc.config import from_dict


@pytest.fixture(autouse=True, scope="session")
def _no_run_cache():
    """The suite runs without `flatdisc run`'s on-disk cache (tests that patch the symbolic
    side must reach it); the cache's own tests switch it on with a folder of their own."""
    mp = pytest.MonkeyPatch()
    mp.setenv("FLATDISC_NO_CACHE", "1")
    yield
    mp.undo()


@pytest.fixture
def no_numba(monkeypatch):
    """Numba switched off (FLATDISC_NO_NUMBA=1) for the test, its cached lookup cleared."""
    from flatdisc.scheme import jit

    monkeypatch.setenv(jit.DISABLE_ENV, "1")
    jit._numba.cache_clear()
    yield
    monkeypatch.delenv(jit.DISABLE_ENV)
    jit._numba.cache_clear()


@pytest.fixture
def cli(capsys) -> Callable[..., tuple[int, str, str]]:
    """``cli("run", "--json", …)``: run ``flatdisc`` in-process; (exit code, stdout, stderr)."""

    def run(*argv: str) -> tuple[int, str, str]:
        code = main([str(a) for a in argv])
        out, err = capsys.readouterr()
        return code, out, err

    return run


@pytest.fixture
def write(tmp_path) -> Callable[..., Path]:
    """``write(text, name="case.toml")``: the text as a file in the test's temporary folder."""

    def put(text: str, name: str = "case.toml") -> Path:
        path = tmp_path / name
        path.write_text(text)
        return path

    return put


UNICYCLE = {
    "name": "unicycle",
    "system": {
        "states": ["px", "py", "th"],
        "inputs": ["V", "om"],
        "dynamics": ["V*cos(th)", "V*sin(th)", "om"],
        "operating_point": [0.0, 0.0, 0.3, 1.0],
    },
    "linearization": {
        "compensator_states": ["xi"],
        "new_inputs": ["w1", "w2"],
        "compensator_dynamics": ["w1*cos(th) + w2*sin(th)"],
        "feedback": ["xi", "(w2*cos(th) - w1*sin(th))/xi"],
        "coordinates": ["px", "xi*cos(th)", "py", "xi*sin(th)"],
    },
    "discretization": {"map": "alpha", "alpha": 0.0, "h": 0.05},
}

PVTOL = {
    "name": "pvtol",
    "parameters": {"eps": 0.1},
    "system": {
        "states": ["x", "z", "th", "vx", "vz", "q"],
        "inputs": ["u1", "u2"],
        "dynamics": ["vx", "vz", "q", "-u1*sin(th) + eps*u2*cos(th)", "u1*cos(th) + eps*u2*sin(th) - 1", "u2"],
    },
    "linearization": {
        "compensator_states": ["k1", "k2"],
        "new_inputs": ["w1", "w2"],
        "compensator_dynamics": ["k2", "-sin(th)*w1 + cos(th)*w2 + k1*q**2"],
        "feedback": ["k1 + eps*q**2", "-(cos(th)*w1 + sin(th)*w2 + 2*k2*q)/k1"],
        "coordinates": [
            "x - eps*sin(th)",
            "vx - eps*cos(th)*q",
            "-k1*sin(th)",
            "-k2*sin(th) - k1*q*cos(th)",
            "z + eps*cos(th)",
            "vz - eps*sin(th)*q",
            "k1*cos(th) - 1",
            "k2*cos(th) - k1*q*sin(th)",
        ],
    },
    "discretization": {"map": "alpha", "alpha": 0.0, "h": 0.02},
}


@pytest.fixture(scope="session")
def seed_problem() -> fd.Problem:
    return fd.load(bundled_example("seed"))


@pytest.fixture(scope="session")
def seed_vc(seed_problem) -> fd.VerifiedCertificate:
    return fd.verify(seed_problem.system, seed_problem.certificate)


@pytest.fixture(scope="session")
def seed_model(seed_vc, seed_problem) -> fd.DiscreteModel:
    return fd.discretize(seed_vc, seed_problem.map, seed_problem.h)


@pytest.fixture(scope="session")
def diwold_problem() -> fd.Problem:
    return fd.load(bundled_example("diwold"))


@pytest.fixture(scope="session")
def diwold_vc(diwold_problem) -> fd.VerifiedCertificate:
    return fd.verify(diwold_problem.system, diwold_problem.certificate)


@pytest.fixture(scope="session")
def unicycle_problem() -> fd.Problem:
    return from_dict(UNICYCLE, source="unicycle")


@pytest.fixture(scope="session")
def pvtol_problem() -> fd.Problem:
    return from_dict(PVTOL, source="pvtol")
