"""The README and docs/ stand on their own and their commands stay runnable as written.

The repository must not point outside itself (the paper's scan and the early notes are not in it:
docs/model.md is the project's own model notes); every repository path the docs name exists;
every command in a shell block runs the venv's executables, which setup.py provides.
"""
from __future__ import annotations

import re
from pathlib import Path

import pytest
import tomllib

REPO = Path(__file__).resolve().parents[1]
DOCS = [REPO / "README.md", *sorted((REPO / "docs").glob("*.md"))]
VENV_TOOLS = {"python", "pip", "rerun"}          # what the venv has besides the console scripts
TOP_FOLDERS = ("docs", "config", "test", "tools", "bench", "vibsync_ros", "launch", "resource", ".ci", "examples")


def text_of(path: Path) -> str:
    return path.read_text(encoding="utf-8")


def prose_of(path: Path) -> str:
    """The text without its fenced code blocks."""
    return re.sub(r"```.*?```", "", text_of(path), flags=re.S)


def shell_lines(path: Path) -> list[str]:
    """Command lines of the ```sh blocks (comments and continuation-free lines, as written)."""
    lines = []
    for block in re.findall(r"```sh\n(.*?)```", text_of(path), re.S):
        lines += [line.split(" #")[0].strip() for line in block.splitlines() if line.strip() and
                  not line.lstrip().startswith("#")]
    return lines


def console_scripts() -> set[str]:
    setup = text_of(REPO / "setup.py")
    return set(re.findall(r'"([\w-]+) = vibsync_ros\.[\w.]+:main"', setup))


OUTSIDE = (r"\.\./shared", r"NOTES\.md", r"spec/paper\.md")
"""What a clone does not have: the paper's scan and the early notes beside the repository."""
SOURCES = [path for folder in TOP_FOLDERS for path in sorted((REPO / folder).rglob("*"))
           if path.is_file() and path.suffix in (".py", ".md", ".yaml", ".cfg", ".toml", ".xml", "")
           and "__pycache__" not in path.parts and path != Path(__file__)]


@pytest.mark.parametrize("path", DOCS, ids=lambda p: p.relative_to(REPO).as_posix())
def test_docs_do_not_point_outside_the_repository(path):
    for pattern in OUTSIDE:
        assert not re.search(pattern, text_of(path)), f"{path.name} refers to {pattern}: point to docs/model.md"


def test_no_source_file_points_outside_the_repository():
    """Docstrings, comments, config and tests cite docs/model.md and the paper by equation number."""
    offenders = [f"{path.relative_to(REPO)}:{number}" for path in SOURCES + [REPO / "setup.py", REPO / "package.xml"]
                 for number, line in enumerate(path.read_text(encoding="utf-8", errors="replace").splitlines(), 1)
                 if any(re.search(pattern, line) for pattern in OUTSIDE)]
    assert not offenders, f"point to docs/model.md instead: {offenders}"


@pytest.mark.parametrize("path", DOCS, ids=lambda p: p.relative_to(REPO).as_posix())
def test_repository_paths_in_the_docs_exist(path):
    base = path.parent
    missing = []
    for quoted in re.findall(r"`([^`\s]+)`", prose_of(path)) + re.findall(r"\]\(([^)\s]+)\)", prose_of(path)):
        candidate = quoted.split("::")[0].rstrip(".,:;")
        if "*" in candidate or "<" in candidate or "://" in candidate or not re.match(r"^[\w./-]+$", candidate):
            continue
        first = candidate.split("/")[0]
        if first in TOP_FOLDERS and "/" in candidate:
            if not (REPO / candidate).exists():
                missing.append(candidate)
        elif candidate.endswith(".md") and "/" not in candidate and path.parent.name == "docs":
            if not (base / candidate).exists() and not (REPO / candidate).exists():
                missing.append(candidate)
    assert not missing, f"{path.name} names paths that do not exist: {missing}"


def test_readme_commands_run_the_venvs_executables():
    """`python tools/drive_study.py` fails outside the venv (no numba): every command names .venv/bin/."""
    scripts, problems = console_scripts(), []
    assert {"conveyor_twin", "scenario_player", "vibsync-sim", "vibsync-plot", "vibsync-status"} <= scripts
    for path in DOCS:
        for line in shell_lines(path):
            for command in re.split(r"&&|;|\||\bdo\b|\bthen\b", line):
                words = command.split()
                if not words or words[0] in ("for", "done", "fi", "cd", "mkdir", "source", "sudo", "git", "ros2",
                                             "colcon", "rosdep", "python3", "export", "kill", "apt-get"):
                    continue
                executable = words[0]
                if executable.startswith(".venv/bin/"):
                    name = executable.removeprefix(".venv/bin/")
                    if name not in scripts | VENV_TOOLS:
                        problems.append(f"{path.name}: {line!r}: .venv/bin/{name} is no console script")
                elif executable in scripts | VENV_TOOLS | {"pytest"}:
                    problems.append(f"{path.name}: {line!r}: write .venv/bin/{executable}")
    for path in DOCS:
        for bare in re.findall(r"`(python (?:-m )?[\w/.-]+[^`]*)`", prose_of(path)):
            problems.append(f"{path.name}: `{bare}`: write .venv/bin/python")
    assert not problems, "\n".join(problems)


def test_the_quick_test_command_deselects_a_registered_marker():
    readme = text_of(REPO / "README.md")
    assert ".venv/bin/python -m pytest -m 'not slow'" in readme
    markers = tomllib.loads(text_of(REPO / "pyproject.toml"))["tool"]["pytest"]["ini_options"]["markers"]
    assert any(marker.startswith("slow:") for marker in markers)


# --- The README is a tour; the pages link up ----------------------------------------------

README_MAX_LINES = 300
MARKDOWN = [path for path in sorted(REPO.rglob("*.md"))
            if not any(part.startswith(".") or part in ("build", "install", "__pycache__")
                       for part in path.relative_to(REPO).parts)]
"""The project's markdown files: not those of hidden folders (.venv, .pytest_cache: pytest writes a README.md
there after a first run), nor of colcon's build and install."""


def headings_of(path: Path) -> list[str]:
    """The markdown headings of a file, outside its fenced code blocks, as written."""
    return [line.lstrip("#").strip() for line in prose_of(path).splitlines() if re.match(r"#{1,6} ", line)]


def anchor_of(heading: str) -> str:
    """GitHub's anchor of a heading: lower case, punctuation dropped, spaces to hyphens."""
    return re.sub(r"[^\w\- ]", "", heading.lower()).replace(" ", "-")


def test_readme_is_a_short_tour():
    lines = text_of(REPO / "README.md").splitlines()
    assert len(lines) <= README_MAX_LINES, f"README.md has {len(lines)} lines: move detail to docs/"


@pytest.mark.parametrize("path", MARKDOWN, ids=lambda p: p.relative_to(REPO).as_posix())
def test_no_heading_twice(path):
    headings = headings_of(path)
    twice = sorted({heading for heading in headings if headings.count(heading) > 1})
    assert not twice, f"{path.relative_to(REPO)} has these headings more than once: {twice}"


@pytest.mark.parametrize("path", DOCS, ids=lambda p: p.relative_to(REPO).as_posix())
def test_every_relative_link_resolves(path):
    """A link [text](target#anchor) to a file of the repository: the file exists, the anchor is a heading of it."""
    broken = []
    for target in re.findall(r"\]\(([^)\s]+)\)", prose_of(path)):
        if "://" in target or target.startswith("mailto:"):
            continue
        file_part, _, anchor = target.partition("#")
        linked = (path.parent / file_part).resolve() if file_part else path
        if not linked.exists():
            broken.append(f"{target} (no file {linked.relative_to(REPO) if linked.is_relative_to(REPO) else linked})")
        elif anchor and linked.suffix == ".md" and anchor not in {anchor_of(h) for h in headings_of(linked)}:
            broken.append(f"{target} (no heading with anchor #{anchor} in {linked.relative_to(REPO)})")
    assert not broken, f"{path.relative_to(REPO)}: broken links: {broken}"


def test_readme_links_every_docs_page():
    readme = text_of(REPO / "README.md")
    unlinked = [page.name for page in sorted((REPO / "docs").glob("*.md")) if f"](docs/{page.name}" not in readme]
    assert not unlinked, f"README.md does not link {unlinked}"


def test_the_anchor_rule_is_githubs():
    assert anchor_of("Without ros2cli: the pip route") == "without-ros2cli-the-pip-route"
    assert anchor_of("Figures: `vibsync-plot`") == "figures-vibsync-plot"
