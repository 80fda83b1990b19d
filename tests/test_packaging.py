"""Packaging: every package is installed, the scenarios ship as package data and work
from any folder, and the public names of `climbot` resolve."""

import os
import subprocess
import sys
import tomllib
import zipfile
from pathlib import Path

import pytest

import climbot
from climbot.scenario import ScenarioError, load, shipped_scenarios

ROOT = Path(__file__).resolve().parents[1]


def test_every_package_folder_is_in_pyproject():
    listed = set(tomllib.loads((ROOT / "pyproject.toml").read_text())["tool"]["setuptools"]
                 ["packages"])
    found = {p.parent.relative_to(ROOT).as_posix().replace("/", ".")
             for pkg in ("climbot", "ocp") for p in (ROOT / pkg).rglob("__init__.py")}
    assert found | {"climbot.scenarios"} == listed


def test_shipped_scenarios_load_by_name():
    names = shipped_scenarios()
    assert {p.stem for p in (ROOT / "scenarios").glob("*.toml")} == set(names)
    bracket = load("bracket")
    assert bracket.params.collision.obstacles and "shipped" in bracket.source
    with pytest.raises(ScenarioError, match="name of a shipped one: bracket"):
        load("no-such-scenario")


def test_the_public_names_resolve():
    import ocp
    for package in (climbot, ocp):
        for name in package.__all__:
            assert getattr(package, name) is not None, (package.__name__, name)
        with pytest.raises(AttributeError):
            package.no_such_name  # noqa: B018


@pytest.mark.slow
def test_an_installed_wheel_runs_shipped_scenarios_from_an_empty_folder(tmp_path):
    """Not an editable install: the wheel built from this tree, unpacked on its own path,
    runs `--config bracket` from an empty folder (the scenarios are package data)."""
    wheels = tmp_path / "wheels"
    subprocess.run([sys.executable, "-m", "pip", "wheel", "-q", "--no-deps", "-w",
                    str(wheels), str(ROOT)], check=True, capture_output=True)
    (wheel,) = wheels.glob("climbot-*.whl")
    site = tmp_path / "site"
    zipfile.ZipFile(wheel).extractall(site)
    assert (site / "climbot/scenarios/bracket.toml").is_file()
    empty = tmp_path / "empty"
    empty.mkdir()
    env = {**os.environ, "PYTHONPATH": str(site)}
    where = subprocess.run([sys.executable, "-c", "import climbot, ocp; "
                            "print(climbot.__file__); print(ocp.__file__)"],
                           cwd=empty, env=env, capture_output=True, text=True, check=True)
    assert all(line.startswith(str(site)) for line in where.stdout.split())
    run = subprocess.run([sys.executable, "-m", "climbot.cli", "optimise", "--config",
                          "bracket", "--step", "1", "--N", "10", "--collisions", "off", "--no-fly",
                          "--out", "out"], cwd=empty, env=env, capture_output=True, text=True)
    assert run.returncode == 0, run.stderr
    assert (empty / "out" / "trajectory.csv").is_file()


@pytest.mark.parametrize("argv", [["verify", "."], ["track", "x.csv", "--plant-engine",
                                                     "mujoco"]])
def test_a_missing_mujoco_is_one_line_naming_the_extra(monkeypatch, capsys, argv):
    from climbot.cli import main
    monkeypatch.setitem(sys.modules, "mujoco", None)  # `import mujoco` now raises
    assert main(argv) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "pip install 'climbot[mujoco]'" in err[0], err
