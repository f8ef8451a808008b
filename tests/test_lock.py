"""The lock the README installs with is consistent with pyproject.toml's ranges."""

import importlib.util
import re
import tomllib

import pytest
from packaging.requirements import Requirement
from packaging.utils import canonicalize_name

from .conftest import REPO

_spec = importlib.util.spec_from_file_location("beyond_lock", REPO / "scripts" / "beyond_lock.py")
beyond_lock = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(beyond_lock)


def project_requirements() -> list[Requirement]:
    project = tomllib.loads((REPO / "pyproject.toml").read_text(encoding="utf-8"))["project"]
    extras = project["optional-dependencies"]
    listed = project["dependencies"] + extras["test"] + extras["docs"]
    return [Requirement(r) for r in listed]


@pytest.mark.parametrize("python", ["3.11", "3.12", "3.13"])
def test_every_dependency_is_locked_within_its_range(python):
    pins = beyond_lock.lock_pins({"python_version": python, "python_full_version": f"{python}.0",
                                  "sys_platform": "linux", "platform_system": "Linux"})
    for requirement in project_requirements():
        name = canonicalize_name(requirement.name)
        assert name in pins, f"{name} is not in requirements/lock.txt: run scripts/lock.sh"
        assert requirement.specifier.contains(pins[name]), (
            f"requirements/lock.txt has {name}=={pins[name]}, outside pyproject.toml's "
            f"{requirement.specifier}: run scripts/lock.sh")


def test_the_readme_commands_install_with_the_lock():
    readme = (REPO / "README.md").read_text(encoding="utf-8")
    commands = re.search(r"```sh\n(.*?)```", readme, re.S).group(1).splitlines()
    assert len(commands) == 2
    for command, target in zip(commands, [" . ", " '.[test]' "], strict=True):
        assert f".venv/bin/pip install -c requirements/lock.txt{target}" in command
    assert "scripts/lock.sh" in readme
