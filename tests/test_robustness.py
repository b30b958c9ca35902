"""Bad input of every kind ends in one typed line with exit 2 or 3: never a traceback,
a hang or a half-written file."""

from __future__ import annotations

import pytest

from flatdisc.cli import bundled_example

SEED = bundled_example("seed").read_text()


def one_error_line(err: str, kind: str) -> None:
    lines = [line for line in err.splitlines() if line.strip()]
    assert len(lines) == 1 and kind in lines[0] and "Traceback" not in err, err


@pytest.mark.parametrize(
    "old, new, fragment",
    [
        ("h = 0.05", "h = 0.05\nsteps = 3", "unknown key"),
        ("[controller]", "[controler]", "controler: unknown section"),
        ('plant = { method = "RK45", rtol = 1e-10, atol = 1e-12 }', "plant = { rtoll = 1e-10 }", "rtoll: unknown key"),
        ('"x3 + x4*u2"', '"log(0)*x3 + x4*u2"', "not finite"),
        ('states = ["x1", "x2", "x3", "x4"]', 'states = ["x1", "x2", "x3", "__class__"]', "not a valid symbol name"),
        ("horizon = 10.0", "horizon = 1e9", "at most"),
        ("initial_state = [0.5, 0.2, 0.1, 0.2]", "initial_state = [1e200, 0.2, 0.1, 0.2]", "exceeds"),
        ("rtol = 1e-10", "rtol = 1e-300", "below what solve_ivp"),
        ('"0.3 + 0.05*sin(0.4*pi*t)"', '"abs(t)"', "not smooth enough"),
        ("h = 0.05", "h = 1e308", "is too large: A_h, B_h"),
    ],
)
def test_run_rejects_bad_configs_in_one_line(tmp_path, old, new, fragment, cli, write):
    assert old in SEED
    out = tmp_path / "out"
    code, _, err = cli("run", str(write(SEED.replace(old, new))), "--out", str(out))
    assert code in (2, 3), err
    one_error_line(err, fragment)
    assert not out.exists()


def test_unreadable_inputs(tmp_path, cli):
    for path, fragment in (("/dev/zero", "not a regular file"), (str(tmp_path), "not a regular file")):
        code, _, err = cli("check", path)
        assert code == 2
        one_error_line(err, fragment)
    binary = tmp_path / "bin.toml"
    binary.write_bytes(bytes(range(256)) * 8)
    code, _, err = cli("check", str(binary))
    assert code == 2
    one_error_line(err, "not a UTF-8 text file")
    code, _, err = cli("sweep", "--initial-states", str(binary), "--out", str(tmp_path / "o"))
    assert code == 2
    one_error_line(err, "not a UTF-8 text file")


@pytest.mark.parametrize("where", ["afile", "afile/sub"])
def test_unwritable_output_is_exit_2(tmp_path, where, cli):
    (tmp_path / "afile").write_text("x")
    code, _, err = cli("run", "--out", str(tmp_path / where))
    assert code == 2
    one_error_line(err, "argument --out: cannot write")


@pytest.mark.parametrize("command", ["run", "sweep", "compare", "export"])
def test_output_folder_is_checked_before_the_config_is_read(cli, tmp_path, command):
    # the config does not exist: the --out error proves the check ran before any loading
    (tmp_path / "afile").write_text("x")
    extra = {"sweep": ["--samples", "2"], "export": ["--lang", "c"]}.get(command, [])
    code, _, err = cli(command, str(tmp_path / "missing.toml"), *extra, "--out", str(tmp_path / "afile"))
    assert code == 2
    one_error_line(err, "argument --out")
    assert "missing.toml" not in err


def test_library_writes_to_a_file_path_are_an_output_error(tmp_path):
    from flatdisc.errors import OutputError
    from flatdisc.io.files import atomic_write_text

    (tmp_path / "afile").write_text("x")
    with pytest.raises(OutputError):
        atomic_write_text(tmp_path / "afile" / "sub.txt", "y")


def test_failing_certificate_is_one_line(cli, write):
    text = SEED.replace(
        '"(v2 - y*v1 + (1 + x3)*y**3)/(1 + x3 - x4*y)"', '"(v2 + y*v1 - (1 + x3)*y**3)/(1 + x3 - x4*y)"'
    )
    code, _, err = cli("check", str(write(text)))
    assert code == 3
    one_error_line(err, "FlatnessError")
    assert "z3 = " in err and "z5 = " in err


@pytest.mark.parametrize(
    "argv, fragment",
    [
        (["analyze", str(bundled_example("seed")), "--seed", "-1"], "--seed"),
        (["sweep", "--samples", "5", "--seed", "-1"], "--seed"),
        (["sweep", "--samples", "1000000000"], "--samples"),
        (["sweep", "--samples", "2", "--radius", "inf"], "--radius"),
        (["sweep", "--samples", "2", "--substeps", "0"], "--substeps"),
        (["sweep", "--samples", "2", "--check", "-1"], "--check"),
        (["analyze", str(bundled_example("seed")), "--precision", "8"], "--precision"),
        (["compare", "--levels", "30"], "--levels"),
        (["compare", "--levels", "three"], "--levels"),
    ],
)
def test_bad_options_exit_2(tmp_path, argv, fragment, cli):
    code, _, err = cli(*argv, *(["--out", str(tmp_path / "o")] if argv[0] != "analyze" else []))
    assert code == 2
    one_error_line(err, fragment)


def test_files_are_created_with_ordinary_permissions(tmp_path):
    import os

    from flatdisc.io.files import atomic_write_text

    umask = os.umask(0o022)
    try:
        atomic_write_text(tmp_path / "f.txt", "x")
    finally:
        os.umask(umask)
    assert (tmp_path / "f.txt").stat().st_mode & 0o777 == 0o644
