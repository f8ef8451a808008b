"""The installed packages whose versions differ from requirements/lock.txt's for this Python.

CI prints them after installing the newest versions pyproject.toml's ranges allow, so a failure
there names the upstream releases it came with. Exit status 0 either way.

Run:  .venv/bin/python scripts/beyond_lock.py
"""

from importlib.metadata import distributions
from pathlib import Path

from packaging.requirements import Requirement
from packaging.utils import canonicalize_name

LOCK = Path(__file__).resolve().parent.parent / "requirements" / "lock.txt"
NOT_LOCKED = {"pip", "setuptools", "wheel", "postcrash"}  # the installers and the project


def lock_pins(environment: dict[str, str] | None = None) -> dict[str, str]:
    """{package: version} of the lock for a Python (the running one unless ``environment``
    overrides marker variables, e.g. {"python_full_version": "3.13.0"})."""
    pins = {}
    for line in LOCK.read_text(encoding="utf-8").splitlines():
        line = line.split("#", 1)[0].strip()
        if not line:
            continue
        pin = Requirement(line)
        if pin.marker is None or pin.marker.evaluate(environment):
            (version,) = (spec.version for spec in pin.specifier if spec.operator == "==")
            pins[canonicalize_name(pin.name)] = version
    return pins


def main() -> None:
    pins = lock_pins()
    installed = {canonicalize_name(d.metadata["Name"]): d.version for d in distributions()}
    rows = [(name, pins.get(name, "-"), installed.get(name, "-"))
            for name in sorted((pins.keys() | installed.keys()) - NOT_LOCKED)
            if pins.get(name) != installed.get(name)]
    print(f"versions beyond the lock: {len(rows)}")
    for name, locked, now in rows:
        print(f"  {name:28} lock {locked:14} installed {now}")


if __name__ == "__main__":
    main()
