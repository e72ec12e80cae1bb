"""The README and the docs/ pages as they render: short README, code blocks intact, links that
resolve, the layout block naming every package, the generated blocks where their markers are."""

import re
import types
import typing
from pathlib import Path

from pydantic import BaseModel

from tests.conftest import ROOT

README = ROOT / "README.md"
PAGES = sorted((ROOT / "docs").glob("*.md"))
LIST_OR_BLOCK = re.compile(r"(- |\d+\. |\||#|<!--|```)")
LINK = re.compile(r"!?\[[^\]]*\]\(([^)\s]+)\)")
MAX_LINES, MAX_WIDTH = 300, 100


def lines(path: Path = README) -> list[str]:
    return path.read_text(encoding="utf-8").split("\n")


def test_the_readme_reads_in_ten_minutes():
    text = lines()
    assert len(text) - 1 <= MAX_LINES, f"README.md has {len(text) - 1} lines, at most {MAX_LINES}"
    wide = [n for n, line in enumerate(text, 1) if len(line) > MAX_WIDTH]
    assert not wide, f"README.md: lines over {MAX_WIDTH} characters: {wide}"
    assert any("deployment stack" in line for line in text[:15]), "what it is, within 15 lines"
    headings = [line for line in text if line.startswith("## ")]
    for first, then in (("## Prerequisites", "## Set-up"), ("## Set-up", "## Commands")):
        assert headings.index(first) < headings.index(then), (first, then)
    set_up = "\n".join(text[text.index("## Set-up") : text.index("## Commands")])
    assert "make demo" in set_up and "pip install ." in set_up


def test_every_fence_closes_and_no_code_line_is_swallowed_by_a_paragraph():
    for path in [README, *PAGES]:
        name = path.relative_to(ROOT)
        fences = [n for n, line in enumerate(lines(path), 1) if line.startswith("```")]
        assert len(fences) % 2 == 0, f"{name}: a fence opened at line {fences[-1]} never closes"
        inside, previous = False, ""
        for number, line in enumerate(lines(path), 1):
            if line.startswith("```"):
                inside = not inside
            elif not inside and re.match(r" {4,}\S", line):
                # after a paragraph's line, an indented line continues the paragraph: no code
                paragraph = previous.strip() and not previous[0].isspace()
                assert not (paragraph and not LIST_OR_BLOCK.match(previous)), (
                    f"{name}:{number} renders as paragraph text, not code: {line.strip()!r}"
                )
            previous = line


def anchors(path: Path) -> set[str]:
    """The anchors GitHub gives the headings of a page."""
    found = set()
    for line in lines(path):
        if line.startswith("#"):
            title = line.lstrip("#").strip().lower()
            found.add(re.sub(r"[^\w\- ]", "", title).replace(" ", "-"))
    return found


def links(path: Path) -> list[str]:
    """The link targets of a page outside its code blocks and inline code."""
    targets, inside = [], False
    for line in lines(path):
        if line.startswith("```"):
            inside = not inside
        elif not inside:
            targets += LINK.findall(re.sub(r"`[^`]*`", "", line))
    return targets


def test_every_relative_link_points_at_a_file_that_exists():
    broken = []
    for path in [README, *PAGES]:
        for target in links(path):
            if re.match(r"[a-z]+:", target):  # https:, mailto:: not this tree's
                continue
            file, _, anchor = target.partition("#")
            where = (path.parent / file).resolve() if file else path
            if not where.exists() or (
                anchor and where.suffix == ".md" and anchor not in anchors(where)
            ):
                broken.append(f"{path.relative_to(ROOT)}: {target}")
    assert not broken, broken
    assert sum(len(links(path)) for path in [README, *PAGES]) > 30  # the pattern finds links


def test_every_docs_page_is_linked_from_the_readme():
    linked = {(ROOT / target.partition("#")[0]).resolve() for target in links(README)}
    assert PAGES and not [page.name for page in PAGES if page.resolve() not in linked]


def layout_block() -> list[str]:
    text = lines()
    start = text.index("## Layout") + 2
    block: list[str] = []
    for line in text[start:]:
        if line and not line.startswith("    "):
            break
        block.append(line)
    return block


def test_the_layout_block_names_every_package_and_folder_of_the_tree():
    named = {line.split()[0] for line in layout_block() if line.strip() and line[4] != " "}
    nested = {
        line.split()[0] for line in layout_block() if line.startswith("      ") and line[6] != " "
    }
    folders = {f"{p.name}/" for p in ROOT.iterdir() if p.is_dir() and not p.name.startswith(".")}
    folders -= {"runs/", "build/", "dist/"}  # outputs of the tree's own commands
    assert named == {f for f in folders if not f.endswith(".egg-info/")}
    packages = {f"{p.parent.name}/" for p in (ROOT / "deploy").glob("*/*.py")}
    assert nested == packages and {"bus/", "record/", "runs/", "slcan/", "tools/"} <= nested


def test_every_generated_block_has_its_markers_and_names_its_command():
    from docs import generate, readme

    for block in generate.blocks():
        first = readme.read(block.name).split("\n")[0]
        assert first.startswith(f"(written by `{generate.COMMAND} {block.name}`"), first
        assert block.cheap or generate.STAMP.search(first), f"{block.name}: when was it written?"


def test_a_block_is_found_in_the_one_page_that_holds_it(tmp_path, monkeypatch):
    from docs import readme

    (tmp_path / "docs").mkdir()
    (tmp_path / "README.md").write_text("# x\n")
    page = tmp_path / "docs" / "page.md"
    page.write_text("a\n<!-- t:begin -->\nold\n<!-- t:end -->\nb\n")
    monkeypatch.setattr(readme, "ROOT", tmp_path)
    monkeypatch.setattr(readme, "README", tmp_path / "README.md")
    monkeypatch.setattr(readme, "PAGES", tmp_path / "docs")
    assert readme.write("t", "new\n") == page and readme.read("t") == "new\n"
    assert page.read_text() == "a\n<!-- t:begin -->\nnew\n<!-- t:end -->\nb\n"
    (tmp_path / "README.md").write_text("<!-- t:begin -->\n<!-- t:end -->\n")
    try:
        readme.read("t")
    except ValueError as error:
        assert "README.md, docs/page.md" in str(error)
    else:
        raise AssertionError("a block in two files was read")


def test_the_readme_tables_are_what_the_code_gives():
    """The cheap blocks, run again (lockstep and offline, on both cores): none may go stale."""
    from docs import generate, readme

    chosen = [block for block in generate.blocks() if block.cheap]
    tables, _ = generate.produce(chosen, workers=2, figures=None)
    stale = [b.name for b in chosen if readme.read(b.name) != generate.header(b) + tables[b.name]]
    assert not stale, f"stale tables: {generate.COMMAND} {' '.join(stale)}"


def sections_of(model: type[BaseModel]) -> set[type[BaseModel]]:
    """Every section reachable from ``model`` through its fields, ``model`` included."""
    found = {model}
    for info in model.model_fields.values():
        pending = [info.annotation]
        while pending:
            annotation = pending.pop()
            if isinstance(annotation, type) and issubclass(annotation, BaseModel):
                found |= sections_of(annotation) if annotation not in found else set()
            elif typing.get_origin(annotation) is not None or isinstance(
                annotation, types.UnionType
            ):
                pending += typing.get_args(annotation)
    return found


def test_the_scenario_reference_has_every_section_of_the_schema():
    from mecanum_hil.mecanum import config, sweep
    from mecanum_hil.mecanum.reference import SECTIONS, SWEEP_SECTIONS

    rendered = {model for _, model in SECTIONS}
    assert sections_of(config.Scenario) <= rendered, sections_of(config.Scenario) - rendered
    assert config.Plant in rendered
    assert sections_of(sweep.Sweep) <= rendered | {model for _, model in SWEEP_SECTIONS}


def test_the_guest_block_is_read_from_what_make_guest_left(tmp_path):
    """The guest's boot from guest.log, each test's time from junit.xml (slowest first, a
    failure counted), the figures its tests recorded."""
    from docs.figures.speed import guest_table

    (tmp_path / "guest.log").write_text("guest: 6.1.0, booted in 27.73 s (kernel clock), 2 CPUs\n")
    (tmp_path / "figures.json").write_text('{"command_to_first_frame_s": 32.1}\n')
    (tmp_path / "junit.xml").write_text(
        '<testsuites><testsuite name="pytest">'
        '<testcase classname="a" name="test_fast" time="20.4"/>'
        '<testcase classname="b" name="test_slow" time="102.6"><failure message="x"/></testcase>'
        "</testsuite></testsuites>"
    )
    rows = guest_table(tmp_path).strip().split("\n")
    assert rows[2] == "| the guest's boot (its kernel's clock when the suite began) | 27.7 s |"
    assert rows[3] == "| the suite | 1 of 2 passed in 123 s |"
    assert rows[4:6] == ["| `test_slow` | 103 s |", "| `test_fast` | 20 s |"]
    assert rows[6] == "| command to first frame s | 32.10 s |"
