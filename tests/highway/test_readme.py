"""The README's example of CollisionInjection runs as printed and prints what it says."""

import re
import subprocess
import sys

from ..conftest import REPO

SECTION = "## In your own highway-env environment"


def readme_example() -> str:
    text = (REPO / "README.md").read_text(encoding="utf-8")
    section = text[text.index(SECTION):]
    return re.search(r"```python\n(.*?)```", section, re.S).group(1)


def test_the_readme_example_runs_and_prints_what_it_says(tmp_path):
    code = readme_example()
    assert "CollisionInjection(" in code and 'gym.make("roundabout-v0")' in code
    script = tmp_path / "example.py"
    script.write_text(code, encoding="utf-8")
    r = subprocess.run([sys.executable, str(script)], capture_output=True, text=True,
                       cwd=tmp_path, timeout=600)
    assert r.returncode == 0, r.stderr
    lines = r.stdout.splitlines()
    assert lines[0].startswith("recovered: True after ")
    assert float(lines[0].split()[3]) < 1.0
    assert lines[1:] == ["secondary collisions: 0", "back in its lane: True"]
    # And the README says so.
    text = (REPO / "README.md").read_text(encoding="utf-8")
    assert f"`{lines[0]}`" in text


def test_the_readme_striker_example_runs_and_prints_what_it_says(tmp_path):
    text = (REPO / "README.md").read_text(encoding="utf-8")
    section = text[text.index("## highway-env\n"):]
    code = re.search(r"```python\n(.*?)```", section, re.S).group(1)
    assert '"striker"' in code and '"vehicle": "left"' in code
    script = tmp_path / "striker.py"
    script.write_text(code, encoding="utf-8")
    r = subprocess.run([sys.executable, str(script)], capture_output=True, text=True,
                       cwd=tmp_path, timeout=600)
    assert r.returncode == 0, r.stderr
    lines = r.stdout.splitlines()
    assert len(lines) == 3 and lines[1].startswith("recovered: True after ")
    for line in lines:
        assert f"`{line}`" in section
