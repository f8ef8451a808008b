"""The README's example of CollisionInjection and the docs' striker example run as printed and
print what they say."""

import subprocess
import sys

from ..docs_blocks import HIGHWAY_EXAMPLE, STRIKER_EXAMPLE, section_block


def run_as_printed(code: str, tmp_path) -> list[str]:
    """Run a block in a child process, as a user pastes it; the lines it prints."""
    script = tmp_path / "example.py"
    script.write_text(code, encoding="utf-8")
    r = subprocess.run([sys.executable, str(script)], capture_output=True, text=True,
                       cwd=tmp_path, timeout=600)
    assert r.returncode == 0, r.stderr
    return r.stdout.splitlines()


def test_the_readme_example_runs_and_prints_what_it_says(tmp_path):
    text, code = section_block(*HIGHWAY_EXAMPLE)
    assert "CollisionInjection(" in code and 'gym.make("roundabout-v0")' in code
    lines = run_as_printed(code, tmp_path)
    assert lines[0].startswith("recovered: True after ")
    assert float(lines[0].split()[3]) < 1.0
    assert lines[1:] == ["secondary collisions: 0", "back in its lane: True"]
    # And the README says so.
    assert f"`{lines[0]}`" in text


def test_the_docs_striker_example_runs_and_prints_what_it_says(tmp_path):
    section, code = section_block(*STRIKER_EXAMPLE)
    assert '"striker"' in code and '"vehicle": "left"' in code
    lines = run_as_printed(code, tmp_path)
    assert len(lines) == 3 and lines[1].startswith("recovered: True after ")
    for line in lines:
        assert f"`{line}`" in section
