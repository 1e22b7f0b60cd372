"""The package as a user installs it (issue 17): build the wheel from a copy of the
repository, install it into a fresh venv outside the repository, and run the main job
(``sumo-formation run``, no scenario argument) from an empty temporary folder: the
bundled scenario and its network come from the installed package data
(sumo_formation/_data/), not from the repository.

The wheel is installed without its dependencies, which the venv then finds in this
test run's own environment (a ``.pth`` line naming its site-packages, after the venv's
own: the package imported is the wheel's). That the dependencies resolve from
pyproject.toml is what CI's install (``pip install -e ".[dev]"``) shows; unpacking
eclipse-sumo, numba and the rest a second time took 46 s of this test's 90.
"""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
import time
import zipfile
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]

pytestmark = [pytest.mark.slow, pytest.mark.sumo]

#: Not part of a build: version control, environments, outputs, caches.
IGNORED = shutil.ignore_patterns(".git", ".venv", "venv", "runs", "build", "dist",
                                 "__pycache__", "*.egg-info", ".pytest_cache", ".hypothesis",
                                 "*.pyc")


def _env(venv: Path) -> dict[str, str]:
    """The environment of a user of the venv: none of this checkout on the import path."""
    env = {k: v for k, v in os.environ.items()
           if k not in ("PYTHONPATH", "VIRTUAL_ENV", "PYTHONHOME", "PYTHONSTARTUP")}
    env["PATH"] = f"{venv / 'bin'}{os.pathsep}{env.get('PATH', '')}"
    env["VIRTUAL_ENV"] = str(venv)
    env["PYTHONDONTWRITEBYTECODE"] = "1"
    return env


def _run(cmd: list, cwd: Path, env: dict | None = None, timeout: float = 900):
    proc = subprocess.run([str(c) for c in cmd], cwd=cwd, env=env, capture_output=True,
                          text=True, timeout=timeout)
    assert proc.returncode == 0, (f"{' '.join(map(str, cmd))}: exit {proc.returncode}\n"
                                  f"{proc.stdout[-3000:]}\n{proc.stderr[-3000:]}")
    return proc


@pytest.fixture(scope="module")
def installed(tmp_path_factory):
    """(venv, its site-packages' sumo_formation folder, timings [s]) of the built wheel
    installed into a fresh venv."""
    tmp = tmp_path_factory.mktemp("wheel")
    times = {}
    start = time.perf_counter()
    src = tmp / "src"
    shutil.copytree(ROOT, src, ignore=IGNORED)
    _run([sys.executable, "-m", "pip", "wheel", "--no-deps", "-q", "-w", tmp / "dist", src],
         tmp)
    times["build"] = time.perf_counter() - start
    wheels = list((tmp / "dist").glob("sumo_formation-*.whl"))
    assert len(wheels) == 1, wheels
    start = time.perf_counter()
    venv = tmp / "venv"  # a plain venv: no system site-packages, nothing of this checkout
    _run([sys.executable, "-m", "venv", venv], tmp)
    py = venv / "bin" / "python"
    _run([py, "-m", "pip", "install", "-q", "--no-compile", "--no-deps", wheels[0]], tmp,
         _env(venv))
    # the dependencies: this environment's site-packages, after the venv's own (a .pth
    # line is not a site directory: this checkout's editable install is not imported)
    import sysconfig

    own = Path(_run([py, "-c", "import sysconfig; print(sysconfig.get_path('purelib'))"],
                    tmp, _env(venv)).stdout.strip())
    (own / "zz_test_dependencies.pth").write_text(sysconfig.get_path("purelib") + "\n")
    times["install"] = time.perf_counter() - start
    where = _run([py, "-c", "import sumo_formation, pathlib; "
                  "print(pathlib.Path(sumo_formation.__file__).resolve().parent)"],
                 tmp, _env(venv)).stdout.strip()
    yield venv, Path(where), wheels[0], times


def test_wheel_holds_the_scenarios_and_networks(installed):
    venv, package, wheel, times = installed
    names = set(zipfile.ZipFile(wheel).namelist())
    for path in sorted((ROOT / "scenarios").glob("*.toml")):
        assert f"sumo_formation/_data/scenarios/{path.name}" in names
    for path in sorted((ROOT / "networks").rglob("*")):
        if path.is_file() and "__pycache__" not in path.parts:
            rel = path.relative_to(ROOT / "networks").as_posix()
            assert f"sumo_formation/_data/networks/{rel}" in names
    # the package imported by the venv is its own copy, not this checkout
    assert package.is_relative_to(venv.resolve()), package
    assert (package / "_data" / "networks" / "straight.net.xml").is_file()


def test_installed_wheel_runs_the_main_job_from_any_folder(installed, tmp_path):
    venv, package, _, times = installed
    work = tmp_path / "anywhere"
    work.mkdir()
    start = time.perf_counter()
    proc = _run([venv / "bin" / "sumo-formation", "run", "--quiet",
                 "--set", "simulation.duration_s=5"], work, _env(venv))
    times["run"] = time.perf_counter() - start
    out = work / "runs" / "paper"  # the default output folder of the bundled paper.toml
    summary = json.loads((out / "summary.json").read_text())
    assert summary["status"] == "finished", summary.get("message")
    scenario = summary["scenario"]
    assert scenario["name"] == "paper" and scenario["duration_s"] == 5.0
    # the scenario and its network were the installed package data
    assert Path(scenario["source"]).resolve().is_relative_to(package / "_data" / "scenarios")
    assert Path(scenario["road"]["network"]).resolve() == \
        package / "_data" / "networks" / "straight.net.xml"
    veh = (out / "vehicles.csv").read_text().splitlines()
    assert len(veh) == 1 + 4 * 501  # header, 4 vehicles x (5 s / 0.01 s + 1) samples
    assert (out / "sumo" / "fcd.xml").stat().st_size > 0
    assert sorted(p.name for p in work.iterdir()) == ["runs"]  # nothing else written
    print(f"wheel: build {times['build']:.1f} s, venv and install {times['install']:.1f} s, "
          f"run {times['run']:.1f} s; {proc.stderr.strip()[:200]}")


def test_installed_wheel_lists_and_copies_the_scenarios(installed, tmp_path):
    venv, package, _, _ = installed
    env = _env(venv)
    exe = venv / "bin" / "sumo-formation"
    listing = _run([exe, "scenarios"], tmp_path, env).stdout
    assert str(package / "_data" / "scenarios") in listing
    for name in ("paper", "paper-standalone", "hamburg", "study-switch-impact"):
        assert f"\n  {name} " in listing
    _run([exe, "scenarios", "--copy", "paper", "mine"], tmp_path, env)
    copied = tmp_path / "mine" / "scenarios" / "paper.toml"
    assert copied.read_bytes() == (package / "_data" / "scenarios" / "paper.toml").read_bytes()
    ok = _run([exe, "validate", copied, "--quiet"], tmp_path, env).stdout
    assert ok.startswith(f"{copied}: ok (4 vehicles")
    resolved = _run([exe, "validate", copied], tmp_path, env).stdout
    # the copy reads the copied network (its ../networks/), not the package's
    net = tmp_path / "mine" / "networks" / "straight.net.xml"
    assert f'network = "{net.resolve()}"' in resolved
