"""The code blocks of the README and the docs site, for the tests that run them.

The convention (tests/test_docs.py enforces it): every fenced block is run by the tests, but a
``text`` block, which is output or a command the tests cannot run (an install, a server).
``python`` and ``sh`` blocks run; ``toml`` blocks are validated as a scenario or an experiment.
"""

from __future__ import annotations

import re
from dataclasses import dataclass
from pathlib import Path

from .conftest import REPO

FENCE = re.compile(r"^```([^\n`]*)\n(.*?)^```[ \t]*$", re.S | re.M)

# Examples run by tests of their own, which check what they print or give: (page, the heading
# of the section whose first python block it is).
TRACI_EXAMPLE = ("README.md", "## In your own TraCI loop")  # tests/sumo/test_sumo_attach.py
HIGHWAY_EXAMPLE = ("README.md", "## In your own highway-env environment")  # tests/highway/...
STRIKER_EXAMPLE = ("docs/highway.md", "## A striker from the road")  # tests/highway/test_readme
HOST_EXAMPLE = ("docs/development.md", "## Writing a host")  # tests/test_host_interface.py
RUN_BY_THEIR_OWN_TESTS = {
    TRACI_EXAMPLE: "tests/sumo/test_sumo_attach.py",
    HIGHWAY_EXAMPLE: "tests/highway/test_readme.py",
    STRIKER_EXAMPLE: "tests/highway/test_readme.py",
    HOST_EXAMPLE: "tests/test_host_interface.py",
}


@dataclass(frozen=True)
class Block:
    page: str  # relative to the repository
    line: int  # of the opening fence
    language: str
    code: str

    def __str__(self) -> str:
        return f"{self.page}:{self.line} ({self.language or 'no language'})"


def pages() -> list[Path]:
    return [REPO / "README.md", *sorted((REPO / "docs").rglob("*.md"))]


def blocks(path: Path) -> list[Block]:
    text = path.read_text(encoding="utf-8")
    page = path.relative_to(REPO).as_posix()
    return [Block(page, text.count("\n", 0, m.start()) + 1, m.group(1).strip(), m.group(2))
            for m in FENCE.finditer(text)]


def all_blocks() -> list[Block]:
    return [b for path in pages() for b in blocks(path)]


def section_block(page: str, heading: str) -> tuple[str, str]:
    """(the section of ``page`` under ``heading``, its first python block's code)."""
    text = (REPO / page).read_text(encoding="utf-8")
    section = text[text.index(heading + "\n"):]
    following = re.search(r"^## ", section[len(heading):], re.M)
    if following is not None:
        section = section[:len(heading) + following.start()]
    return section, re.search(r"```python\n(.*?)```", section, re.S).group(1)
