"""The docs cannot go stale: every key is described (its reference is generated from those
descriptions), and every code block of the README and the docs site is run or marked as
output (the convention in tests/docs_blocks.py)."""

import importlib.util
import os
import re
import subprocess
import sys
import tomllib
import typing

import pytest
from pydantic import BaseModel

from postcrash.batch.experiment import ExperimentFile, load_experiment
from postcrash.scenario import Scenario, validate

from .conftest import REPO, SCENARIOS
from .docs_blocks import RUN_BY_THEIR_OWN_TESTS, all_blocks, pages, section_block

_spec = importlib.util.spec_from_file_location("docs_hooks", REPO / "docs" / "hooks.py")
hooks = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(hooks)

LANGUAGES = {"python", "sh", "toml", "text"}  # text: output, or a command not to run here


def models_in(annotation: typing.Any) -> list[type[BaseModel]]:
    if isinstance(annotation, type) and issubclass(annotation, BaseModel):
        return [annotation]
    return [m for arg in typing.get_args(annotation) for m in models_in(arg)]


def every_key(model: type[BaseModel], prefix: str = "") -> list[tuple[str, typing.Any]]:
    """(dotted key, field) of every field of a model and, recursively, of its sections."""
    keys = []
    for name, info in model.model_fields.items():
        key = f"{prefix}{name}"
        keys.append((key, info))
        for sub in models_in(info.annotation):
            keys += every_key(sub, f"{key}.")
    return keys


@pytest.mark.parametrize("model", [Scenario, ExperimentFile])
def test_every_key_has_a_description(model):
    undocumented = [key for key, info in every_key(model) if not (info.description or "").strip()]
    assert not undocumented, (
        f"{model.__name__}: keys without a description (Field(..., description='[unit] "
        f"meaning')), which the docs' key reference is made from: {', '.join(undocumented)}")


@pytest.mark.parametrize(("which", "model"), [("scenario", Scenario),
                                               ("experiment", ExperimentFile)])
def test_the_generated_reference_has_every_key_of_every_section(which, model):
    markdown = hooks.key_tables(which)
    for table, section in hooks.sections("", model):
        title = f"### `[{table}]`" if table else "### Top-level keys"
        assert title in markdown
        part = markdown[markdown.index(title):]
        for name, info in section.model_fields.items():
            unit, meaning = hooks.split_unit(info.description)
            assert f"| `{name}` |" in part and meaning.replace("|", "\\|") in part, (table, name)
    # Every section reachable from the file has a table (one met twice, where first met).
    listed = {section for _, section in hooks.sections("", model)}
    for key, info in every_key(model):
        for sub in models_in(info.annotation):
            assert sub in listed, key


def test_the_reference_pages_are_generated():
    for page, which in (("scenario-keys.md", "scenario"), ("experiment-keys.md", "experiment")):
        text = (REPO / "docs" / "reference" / page).read_text(encoding="utf-8")
        assert f"<!-- keys: {which} -->" in text
        assert hooks.on_page_markdown(text).count("| key | type | default | unit | meaning |") > 0


def test_every_block_is_run_or_marked_as_output():
    for path in pages():
        for n, line in enumerate(path.read_text(encoding="utf-8").splitlines(), 1):
            # An indented fence (in a list or an admonition) would escape this test.
            assert not re.match(r"\s+```", line), f"{path.relative_to(REPO)}:{n}: indented fence"
    for block in all_blocks():
        assert block.language in LANGUAGES, (
            f"{block}: a block is python, sh or toml (run by the tests) or text (output)")


def test_the_readme_is_one_screen_and_its_links_resolve():
    text = (REPO / "README.md").read_text(encoding="utf-8")
    assert len(text.splitlines()) <= 150
    for target in re.findall(r"\]\(((?:docs|scenarios)/[^)#]+)", text):
        assert (REPO / target).is_file(), target


def test_the_examples_run_elsewhere_are_in_their_tests():
    for (page, heading), test in RUN_BY_THEIR_OWN_TESTS.items():
        section_block(page, heading)  # the page still has the section and its block
        assert (REPO / test).is_file()


BLOCKS = all_blocks()
ELSEWHERE = {section_block(*where)[1] for where in RUN_BY_THEIR_OWN_TESTS}
README_COMMANDS = BLOCKS[0]  # the README's first block, the two commands CI runs as printed


def distinct(language: str) -> list:
    seen, found = set(), []
    for block in BLOCKS:
        if block.language == language and block.code not in seen and block != README_COMMANDS:
            seen.add(block.code)
            found.append(block)
    return found


@pytest.mark.parametrize("block", distinct("toml"), ids=str)
def test_a_toml_block_is_a_valid_scenario_or_experiment(block, tmp_path):
    data = tomllib.loads(block.code)
    if "base" in data:
        # An experiment, its base relative to scenarios/experiments/ as the shipped ones are.
        experiment = SCENARIOS / "experiments"
        text = re.sub(r'^base = "([^"]+)"',
                      lambda m: f'base = "{(experiment / m.group(1)).resolve().as_posix()}"',
                      block.code, flags=re.M)
        (tmp_path / "experiment.toml").write_text(text, encoding="utf-8")
        assert load_experiment(tmp_path / "experiment.toml").plan()
    else:
        # A scenario (or its sections), its files relative to scenarios/ as the shipped ones are.
        validate(data, str(block), base=SCENARIOS)


@pytest.mark.parametrize("block", distinct("python"), ids=str)
def test_a_python_block_runs(block, tmp_path):
    """From the repository's root; an example with a test of its own (which checks what it
    prints or gives, RUN_BY_THEIR_OWN_TESTS) runs there, not twice."""
    if block.code in ELSEWHERE:
        return
    script = tmp_path / "example.py"
    script.write_text(block.code, encoding="utf-8")
    r = subprocess.run([sys.executable, str(script)], cwd=REPO, capture_output=True, text=True,
                       timeout=600)
    assert r.returncode == 0, r.stderr


@pytest.mark.parametrize("block", distinct("sh"), ids=str)
def test_a_sh_block_runs(block, tmp_path):
    """From a folder of the user's with the repository's scenarios and networks, postcrash on
    the PATH as in an activated environment, and at .venv/bin/postcrash as the README has it."""
    for name in ("scenarios", "networks"):
        (tmp_path / name).symlink_to(REPO / name)
    (tmp_path / ".venv").symlink_to(sys.prefix)
    path = f"{os.path.dirname(sys.executable)}{os.pathsep}{os.environ['PATH']}"
    r = subprocess.run(["bash", "-euo", "pipefail", "-c", block.code], cwd=tmp_path,
                       capture_output=True, text=True, timeout=600, env={**os.environ,
                                                                         "PATH": path})
    assert r.returncode == 0, r.stdout + r.stderr


def test_the_figures_are_small_and_shown():
    """Every figure scripts/docs_figures.py made is on a page, and small."""
    shown = " ".join(path.read_text(encoding="utf-8") for path in pages())
    for png in (REPO / "docs" / "figures").glob("*.png"):
        assert png.stat().st_size < 300_000, png.name
        assert f"figures/{png.name}" in shown, png.name


def test_troubleshooting_quotes_the_compile_message_as_printed():
    from postcrash.cli import _COMPILING

    assert _COMPILING in (REPO / "docs" / "troubleshooting.md").read_text(encoding="utf-8")


LONGEST_PARAGRAPH = 120  # words: a paragraph or a bullet longer than this is split (STYLE.md)
LIST_ITEM = re.compile(r"([-*+]|\d+\.)\s")


def paragraphs(text: str) -> list[str]:
    """The prose of a page: its paragraphs and its bullets (a list item with its continuation
    lines is one), without code blocks, tables and headings."""
    found: list[list[str]] = []
    current: list[str] = []
    fence = False

    def close() -> None:
        if current:
            found.append(current.copy())
            current.clear()

    for line in text.splitlines():
        stripped = line.strip()
        if stripped.startswith("```"):
            fence = not fence
            close()
        elif fence:
            continue
        elif not stripped or stripped.startswith(("|", "#", "!!!", "<!--")):
            close()
        else:
            if LIST_ITEM.match(stripped):
                close()
            current.append(stripped)
    close()
    return [" ".join(lines) for lines in found]


def test_no_paragraph_or_bullet_is_over_120_words():
    long = [f"{path.relative_to(REPO)}: {len(p.split())} words: {p[:60]}..."
            for path in pages() for p in paragraphs(path.read_text(encoding="utf-8"))
            if len(p.split()) > LONGEST_PARAGRAPH]
    assert not long, (f"split these (a paragraph or a bullet is at most {LONGEST_PARAGRAPH} "
                      "words):\n" + "\n".join(long))


def test_a_bullet_is_one_with_its_continuation_lines_and_code_and_tables_are_not_prose():
    text = "- a b\n  c d\n- e\n\n```python\nx y z\n```\n| t | u |\nf g\nh\n"
    assert paragraphs(text) == ["- a b c d", "- e", "f g h"]
