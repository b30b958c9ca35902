"""The package layering: the import-linter contract holds, and README's diagram is that contract."""

from __future__ import annotations

import re
import subprocess
import sys
import tomllib
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


def _contract() -> dict:
    config = tomllib.loads((ROOT / "pyproject.toml").read_text())["tool"]["importlinter"]
    assert config["root_package"] == "flatdisc"
    (contract,) = [c for c in config["contracts"] if c["type"] == "layers"]
    return contract


def test_layers_contract_is_kept():
    pytest.importorskip("importlinter")
    script = Path(sys.executable).with_name("lint-imports")
    if not script.exists():
        pytest.skip("lint-imports is not installed next to this interpreter")
    out = subprocess.run([str(script), "--no-cache"], cwd=ROOT, capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, out.stdout[-3000:] + out.stderr[-2000:]


def test_contract_covers_every_subpackage_and_module():
    contract = _contract()
    assert contract["containers"] == ["flatdisc"] and contract["exhaustive"] is True
    listed = {name.strip() for layer in contract["layers"] for name in layer.split("|")}
    pkg = ROOT / "src" / "flatdisc"
    children = {p.stem for p in pkg.glob("*.py") if p.name != "__init__.py"}
    children |= {p.name for p in pkg.iterdir() if (p / "__init__.py").exists()}
    assert listed == children


def test_readme_layout_diagram_is_the_contract():
    readme = (ROOT / "README.md").read_text()
    section = readme[readme.index("## Layout") :]
    block = re.search(r"```\n(.*?)```", section, re.S).group(1)
    drawn = []
    for line in block.splitlines():
        names = re.match(r"^([\w./]+(?: \| [\w./]+)*)", line)
        if names:
            drawn.append(" | ".join(n.removesuffix("/").removesuffix(".py") for n in names.group(1).split(" | ")))
    assert drawn == [" | ".join(n.strip() for n in layer.split("|")) for layer in _contract()["layers"]]
