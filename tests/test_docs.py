"""The documentation (docs/ and the README) against the code: every Python block runs, every
relative link lands in the repository, and the references list what the code has (every public
name, every command and option, every scenario key). Fast: no Sphinx build here (see
test_docs_build.py for that)."""

from __future__ import annotations

import os
import re
import subprocess
import sys
import tomllib
from collections import Counter
from pathlib import Path
from typing import Any

import pytest

import dqlqr
from dqlqr.scenario import SCHEMA, load_scenario

ROOT = Path(__file__).resolve().parents[1]
DOCS = ROOT / "docs"
README = ROOT / "README.md"


def pages() -> list[Path]:
    """Every Markdown page of the site (the build's output left out) and the README."""
    found = [p for p in DOCS.rglob("*.md") if "_build" not in p.relative_to(DOCS).parts]
    return [README, *sorted(found)]


def name(page: Path) -> str:
    return str(page.relative_to(ROOT))


def without_code(text: str) -> str:
    """The text with its fenced code blocks and inline code blanked (links live outside them)."""
    text = re.sub(r"^(```|~~~).*?^\1[ \t]*$", "", text, flags=re.S | re.M)
    return re.sub(r"`[^`\n]*`", "", text)


# ------------------------------------------------------------------------- code blocks

PYTHON_BLOCK = re.compile(r"^```python[ \t]*\n(.*?)^```[ \t]*$", re.S | re.M)
WITH_PYTHON = [p for p in pages() if PYTHON_BLOCK.search(p.read_text(encoding="utf-8"))]


def test_the_extractor_finds_every_block() -> None:
    text = "x\n```python\na = 1\n```\n\n```bash\nls\n```\n```python\nb = a + 1\n```\n"
    assert PYTHON_BLOCK.findall(text) == ["a = 1\n", "b = a + 1\n"]
    assert len(WITH_PYTHON) >= 5  # the README, tutorials and how-to guides have examples


@pytest.mark.parametrize("page", WITH_PYTHON, ids=[name(p) for p in WITH_PYTHON])
def test_python_blocks_run(page: Path, tmp_path: Path) -> None:
    """A page's blocks run as written, in order, in one fresh interpreter (a page is one
    session, as a reader copying them would have it), in an empty folder."""
    blocks = PYTHON_BLOCK.findall(page.read_text(encoding="utf-8"))
    script = "\n\n".join(f"# --- block {i + 1} of {name(page)}\n{b}" for i, b in enumerate(blocks))
    env = {
        **os.environ,
        "MPLBACKEND": "Agg",
        "OPENBLAS_NUM_THREADS": "1",
        "PYTHONPATH": os.pathsep.join([str(ROOT / "src"), str(ROOT / "cli")]),
    }
    out = subprocess.run(
        [sys.executable, "-c", script], cwd=tmp_path, env=env, capture_output=True, text=True,
        timeout=600, check=False,
    )  # fmt: skip
    assert out.returncode == 0, f"{name(page)}: a python block failed:\n{out.stderr[-3000:]}"


# ------------------------------------------------------------------------------- links

LINK = re.compile(r"!?\[(?:[^\]\n]|\n(?!\n))*?\]\(([^)\s]+)\)")


def slug(heading: str) -> str:
    """The anchor of a heading, as GitHub and MyST (``myst_heading_anchors``) make it."""
    text = re.sub(r"[^\w\- ]", "", heading.strip().lower().replace("`", ""))
    return text.replace(" ", "-")


def anchors(page: Path) -> set[str]:
    text = re.sub(r"^```.*?^```[ \t]*$", "", page.read_text(encoding="utf-8"), flags=re.S | re.M)
    return {slug(h) for h in re.findall(r"^#{1,6} +(.+?)[ \t]*$", text, flags=re.M)}


def bad_links(page: Path) -> list[str]:
    bad = []
    for target in LINK.findall(without_code(page.read_text(encoding="utf-8"))):
        if re.match(r"[a-z]+:", target):  # https:, mailto:: checked by nobody offline
            continue
        path, _, anchor = target.partition("#")
        where = page if not path else (page.parent / path)
        resolved = Path(os.path.normpath(where.absolute()))  # inside the tree as written
        if not resolved.is_relative_to(ROOT):
            bad.append(f"{target}: outside the repository")
        elif not where.exists():
            bad.append(f"{target}: no such file")
        elif anchor and where.suffix == ".md" and anchor not in anchors(where):
            bad.append(f"{target}: no heading #{anchor} in {where.name}")
    return bad


def test_the_link_checker_sees_bad_links(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr(sys.modules[__name__], "ROOT", tmp_path)
    (tmp_path / "b.md").write_text("# A heading, with `code`\n")
    page = tmp_path / "a.md"
    page.write_text(
        "[ok](b.md) [ok too](b.md#a-heading-with-code) ![img](c.png) [web](https://x.org)\n"
        "[anchor](b.md#nope) [out](../../etc/passwd) `[in code](nope.md)`\n"
    )
    assert bad_links(page) == [
        "c.png: no such file",
        "b.md#nope: no heading #nope in b.md",
        "../../etc/passwd: outside the repository",
    ]


@pytest.mark.parametrize("page", pages(), ids=[name(p) for p in pages()])
def test_relative_links_land_in_the_repository(page: Path) -> None:
    assert bad_links(page) == []


@pytest.mark.parametrize("page", pages(), ids=[name(p) for p in pages()])
def test_no_page_points_outside_the_repository(page: Path) -> None:
    """No path of the machine the docs were written on (the notes users do not have)."""
    text = page.read_text(encoding="utf-8")
    assert not re.findall(r"/work/|shared/notes|/home/\w+|/root/", text)


# ------------------------------------------------------------------------------ tables


def site_extensions() -> list[str]:
    """``myst_enable_extensions`` of docs/conf.py (read, not imported: conf.py sets up a build)."""
    import ast

    for node in ast.parse((DOCS / "conf.py").read_text(encoding="utf-8")).body:
        if (
            isinstance(node, ast.Assign)
            and getattr(node.targets[0], "id", "") == "myst_enable_extensions"
        ):
            return list(ast.literal_eval(node.value))
    raise AssertionError("docs/conf.py sets no myst_enable_extensions")


def built_html(page: Path) -> str:
    """The page as the site renders it: the site's own file when a build newer than the page
    is there (``docs/_build/html``, which the README's docs command writes before the tests in
    CI), else the page through MyST's docutils writer, the parser and extensions the site uses
    (about 30 ms a page: no second Sphinx build)."""
    if page.is_relative_to(DOCS):
        built = DOCS / "_build" / "html" / page.relative_to(DOCS).with_suffix(".html")
        if built.is_file() and built.stat().st_mtime >= page.stat().st_mtime:
            return built.read_text(encoding="utf-8")
    from docutils.core import publish_string
    from myst_parser.parsers.docutils_ import Parser

    settings = {
        "myst_enable_extensions": site_extensions(),
        "report_level": 5,  # the site's roles and directives are Sphinx's: not this check's
        "halt_level": 5,
        "output_encoding": "unicode",
    }
    text = page.read_text(encoding="utf-8")
    return str(publish_string(text, parser=Parser(), writer="html5", settings_overrides=settings))


def html_tables(html: str) -> list[list[list[str]]]:
    """Every table of ``html``: its rows (the header's first), each the text of its cells."""
    from html.parser import HTMLParser

    tables: list[list[list[str]]] = []

    class Tables(HTMLParser):
        cell: list[str] | None = None

        def handle_starttag(self, tag: str, attrs: Any) -> None:
            if tag == "table":
                tables.append([])
            elif tag == "tr" and tables:
                tables[-1].append([])
            elif tag in ("td", "th") and tables and tables[-1]:
                self.cell = []

        def handle_endtag(self, tag: str) -> None:
            if tag in ("td", "th") and self.cell is not None:
                tables[-1][-1].append("".join(self.cell).strip())
                self.cell = None

        def handle_data(self, data: str) -> None:
            if self.cell is not None:
                self.cell.append(data)

    Tables(convert_charrefs=True).feed(html)
    return tables


def source_tables(text: str) -> list[list[str]]:
    """The Markdown tables of a page outside code blocks: their lines, the delimiter row left
    out."""
    text = re.sub(r"^(```|~~~).*?^\1[ \t]*$", "", text, flags=re.S | re.M)
    out: list[list[str]] = []
    block: list[str] = []
    for line in [*text.splitlines(), ""]:
        if line.lstrip().startswith("|"):
            block.append(line)
            continue
        if len(block) >= 2 and re.fullmatch(r"\s*\|?(\s*:?-+:?\s*\|)+\s*:?-*:?\s*", block[1]):
            out.append([block[0], *block[2:]])
        block = []
    return out


def words(text: str) -> Counter[str]:
    """The words a reader sees, but those of links and roles (MyST's docutils writer cannot
    resolve a link to another page or a Sphinx role, and drops their text), comments and
    escapes."""
    text = re.sub(r"\[[^\]]*\]\([^)]*\)|\{[\w:-]+\}`[^`]*`|<!--.*?-->|\\", " ", text)
    return Counter(re.findall(r"[A-Za-z0-9_]+", text))


def broken_tables(page: Path) -> list[str]:
    """Rows of the page's tables that the site renders without their header's cells, or
    with text of the source lost or a code span broken (a ``|`` inside code ends a cell in
    a Markdown table unless written ``\\|``)."""
    rendered = [t for t in html_tables(built_html(page)) if t and t[0]]
    bad: list[str] = []
    for source in source_tables(page.read_text(encoding="utf-8")):
        header = words(source[0])
        match = next((t for t in rendered if words(" ".join(t[0])) == header), None)
        if match is None:
            bad.append(f"{source[0].strip()[:60]}: not rendered as a table")
            continue
        rendered.remove(match)
        for line, cells in zip(source[1:], match[1:], strict=False):
            lost = words(line) - words(" ".join(cells))
            if len(cells) != len(match[0]) or lost or any("`" in c for c in cells):
                why = (
                    f"{len(cells)} cells for {len(match[0])} headers"
                    if len(cells) != len(match[0])
                    else f"lost {' '.join(sorted(lost))}"
                    if lost
                    else "a code span broken"
                )
                bad.append(f"{line.strip()[:60]}...: {why}")
        if len(match) != len(source):
            bad.append(
                f"{source[0].strip()[:60]}: {len(match) - 1} rows rendered of {len(source) - 1}"
            )
    return bad


def test_the_table_checker_sees_broken_rows(tmp_path: Path) -> None:
    page = tmp_path / "t.md"
    page.write_text(
        "| a | b |\n|---|---|\n| `x \\| y` | fine |\n| `|z|` | lost |\n| one | two | three |\n"
    )
    assert [b.split(": ")[-1] for b in broken_tables(page)] == ["lost lost", "lost three"]


def test_every_table_row_has_its_headers_cells() -> None:
    """Every table of the site and the README, as rendered (:func:`built_html`), has every row
    with its header's cells and all of its text."""
    bad = {name(p): broken_tables(p) for p in pages()}
    assert not {k: v for k, v in bad.items() if v}


def test_the_readme_is_a_front_page() -> None:
    lines = README.read_text(encoding="utf-8").splitlines()
    assert len(lines) <= 200
    assert lines[0] == "# dqlqr"
    assert any("sphinx-build -W --keep-going -n -b html docs docs/_build/html" in x for x in lines)


# ----------------------------------------------------------------------- the references


def test_every_public_name_has_its_entry() -> None:
    text = (DOCS / "reference" / "api.md").read_text(encoding="utf-8")
    directive = r"^\.\. (?:autofunction|autoclass|autoexception|py:data):: dqlqr\.(\w+)"
    documented = re.findall(directive, text, flags=re.M)
    missing = sorted(set(dqlqr.__all__) - set(documented))
    assert not missing, f"api.md: no entry for these names of dqlqr.__all__: {missing}"
    assert sorted(documented) == sorted(dqlqr.__all__)  # and none for a name not public
    assert len(documented) == len(set(documented))


def cli_reference_lines() -> list[str]:
    """What the CLI reference's ``.. click::`` directive renders, command by command."""
    sys.path.insert(0, str(DOCS / "_ext"))
    try:
        import sphinx_click.ext as ext
        import typer_click
    finally:
        sys.path.remove(str(DOCS / "_ext"))
    typer_click.setup(None)
    lines: list[str] = []

    def visit(command: Any, name: str, parent: Any) -> None:
        ctx = ext.click.Context(command, info_name=name, parent=parent)
        lines.extend(ext._format_command(ctx, "full"))
        for sub_name, sub in getattr(command, "commands", {}).items():
            visit(sub, sub_name, ctx)

    visit(typer_click.dqlqr_command, "dqlqr", None)
    return lines


def test_every_command_and_option_is_in_the_cli_reference() -> None:
    page = (DOCS / "reference" / "cli.md").read_text(encoding="utf-8")
    assert ".. click:: typer_click:dqlqr_command" in page and ":nested: full" in page
    rendered = "\n".join(cli_reference_lines())
    from typer.main import get_command

    from dqlqr_cli.app import app

    root = get_command(app)
    commands = getattr(root, "commands", {})
    assert {"robots", "plan", "simulate", "reproduce", "view", "sweep", "optimality"} <= {*commands}
    for cmd_name, command in [("", root), *commands.items()]:
        program = f".. program:: dqlqr {cmd_name}".rstrip()
        assert re.search(rf"^{re.escape(program)}$", rendered, flags=re.M), program
        section = rendered.split(program + "\n")[1].split(".. program::")[0]
        for param in command.params:
            for opt in [*getattr(param, "opts", []), *getattr(param, "secondary_opts", [])]:
                if opt.startswith("-"):
                    assert f".. option:: {opt}" in section or f", {opt}" in section, (cmd_name, opt)


SCENARIO_PAGE = DOCS / "reference" / "scenario.md"


def scenario_rows() -> dict[str, dict[str, str]]:
    """``{table: {key: default}}`` from the scenario reference's tables."""
    rows: dict[str, dict[str, str]] = {}
    table = None
    for line in SCENARIO_PAGE.read_text(encoding="utf-8").splitlines():
        heading = re.match(r"^## \[\[?(\w+)\]\]?\s*$", line)
        if heading:
            table = heading.group(1)
            rows.setdefault(table, {})
        row = re.match(r"^\| `(\w+)` \| (.*?) \|", line)
        if row and table is not None:
            assert row.group(1) not in rows[table], f"[{table}] {row.group(1)}: two rows"
            rows[table][row.group(1)] = row.group(2).strip()
    return rows


def test_every_scenario_key_has_its_row() -> None:
    rows = scenario_rows()
    accepted = {(t, k) for t, keys in SCHEMA.items() for k in keys}
    documented = {(t, k) for t, keys in rows.items() for k in keys}
    missing = sorted(f"[{t}] {k}" for t, k in accepted - documented)
    stale = sorted(f"[{t}] {k}" for t, k in documented - accepted)
    assert not missing, f"{SCENARIO_PAGE.name}: no row for these keys the reader accepts: {missing}"
    assert not stale, f"{SCENARIO_PAGE.name}: rows for keys the reader refuses: {stale}"
    assert list(rows) == list(SCHEMA)  # the tables in the reader's order


#: The tables a key's default is checked in, beyond ``[robot] name = "comau_smart_six"`` and the
#: key's own table (a default of one kind of table is only meaningful in that kind).
CONTEXT: dict[str, dict[str, Any]] = {
    "robot": {
        "robot": {
            "urdf": str(ROOT / "urdf" / "comau_smart_six.urdf"),
            "frame": "tool",
            "q0": [0.0, 0.0, -1.5707963267948966, 0.0, 1.5707963267948966, 0.0],
        }
    },
    "plant": {
        "robot": {"name": "ur5", "q0": [0.1, -1.3, 1.7, -1.8, -1.67, 0.4]},
        "time": {"horizon": 0.1},
        "plant": {"kind": "dynamic"},
    },
}


def inputs(data: dict[str, Any], folder: Path) -> Any:
    path = folder / "scenario.toml"
    path.write_text(toml_text(data))
    desc = load_scenario(path).describe()
    desc.pop("path"), desc.pop("name")
    return desc


def toml_text(data: dict[str, Any]) -> str:
    import json

    out = []
    for table, keys in data.items():
        out.append(f"[{table}]")
        out += [f"{k} = {json.dumps(v)}" for k, v in keys.items()]
    return "\n".join(out) + "\n"


def test_documented_defaults_are_the_readers(tmp_path: Path) -> None:
    """Where a default is a TOML value, a scenario with the key set to it has the same inputs
    (``Scenario.describe()``) as one without the key; a default the reader refuses in the key's
    table's context (a key of another kind, say) is not checkable there and is skipped."""
    checked, wrong = [], []
    for table, keys in scenario_rows().items():
        base: dict[str, dict[str, Any]] = {"robot": {"name": "comau_smart_six"}, table: {}}
        for t, values in CONTEXT.get(table, {}).items():
            base[t] = dict(values)
        try:
            without = inputs(base, tmp_path)
        except dqlqr.DqlqrError:
            continue
        for key, default in keys.items():
            literal = re.fullmatch(r"`(.+)`", default)
            if literal is None or key in base.get(table, {}):
                continue
            value = tomllib.loads(f"v = {literal.group(1)}")["v"]
            data = {t: dict(v) for t, v in base.items()}
            data[table][key] = value
            try:
                with_key = inputs(data, tmp_path)
            except dqlqr.DqlqrError:
                continue
            checked.append(f"[{table}] {key}")
            if with_key != without:
                wrong.append(f"[{table}] {key} = {literal.group(1)}")
    assert not wrong, (
        f"{SCENARIO_PAGE.name}: these documented defaults are not the reader's: {wrong}"
    )
    assert len(checked) >= 25, checked  # the check ran on most keys
