"""Build script beside pyproject.toml (which holds the project's metadata): the package
and, as its package data, the bundled scenarios and networks.

The repository keeps ``scenarios/`` and ``networks/`` at its top level (every command in
README.md names them so, and a scenario reaches its network as ``../networks/...``). A
built wheel carries them inside the package, as ``sumo_formation/_data/scenarios/`` and
``sumo_formation/_data/networks/``: two folders side by side as in the repository, so
that the scenarios' relative paths hold unchanged. setuptools maps the two folders to
those package names (``package_dir``) and copies their files as package data; nothing is
duplicated in the repository and no symbolic link is needed.
:mod:`sumo_formation.cli.bundled` finds them through :mod:`importlib.resources`: inside
the package in an installed wheel, else beside the package (a checkout, an editable
install). tests/test_wheel.py builds the wheel, installs it into a fresh venv and runs the
main job from a temporary folder.
"""

from setuptools import find_packages, setup

#: The repository's data folders and the package names they ship under.
DATA = {"sumo_formation._data.scenarios": "scenarios",
        "sumo_formation._data.networks": "networks"}

setup(
    packages=find_packages(include=["sumo_formation", "sumo_formation.*"]) + list(DATA),
    package_dir=DATA,
    package_data={
        # the JSON Schema of summary.json (sumo_formation/record/summary.py)
        "sumo_formation.record": ["*.json"],
        "sumo_formation._data.scenarios": ["*.toml"],
        # the networks, their plain-XML sources and notes, and the TAVF Hamburg scenario
        # with its licence (EPL-2.0) and notice
        "sumo_formation._data.networks": ["*.xml", "*.md", "tavf-hamburg/*"],
    },
)
