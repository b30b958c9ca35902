"""The error policy: one hierarchy, exported from the package, with the exit codes of the CLI."""

from __future__ import annotations

import pytest

import flatdisc as fd
from flatdisc import errors

PUBLIC = (
    "FlatdiscError",
    "InputError",
    "ConfigError",
    "MapError",
    "OutputError",
    "RefusalError",
    "FlatnessError",
    "ChartError",
    "InverseError",
    "PlantError",
    "UnstableGainError",
    "TrackingError",
)


@pytest.mark.parametrize("name", PUBLIC)
def test_error_classes_are_exported(name):
    assert getattr(fd, name) is getattr(errors, name) and name in fd.__all__
    assert issubclass(getattr(fd, name), fd.FlatdiscError)


def test_exit_codes_follow_the_two_branches():
    for cls in (fd.ConfigError, fd.MapError, fd.OutputError):
        assert issubclass(cls, fd.InputError) and cls.exit_code == 2
    for cls in (fd.FlatnessError, fd.ChartError, fd.InverseError, fd.PlantError, fd.UnstableGainError):
        assert issubclass(cls, fd.RefusalError) and cls.exit_code == 3


def test_a_plant_failure_is_not_a_chart_exit():
    err = fd.PlantError("blew up", state=[1.0]).located(step=2, time=0.1)
    assert isinstance(err, fd.RefusalError) and not isinstance(err, fd.ChartError)
    assert (err.step, err.time, err.reason) == (2, 0.1, "blew up")
    assert issubclass(fd.InverseError, fd.ChartError)
