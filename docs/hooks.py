"""MkDocs hooks for the raypath reference (mkdocs.yml, ``hooks:``).

- The import layout (pyproject's setuptools ``package-dir``: ``physics/`` is
  ``raypath.physics``, ...) is mirrored by symbolic links in ``build/docs-src/``, the
  path mkdocstrings reads the source from (griffe reads the files, it imports nothing).
- The validation notebooks (``validation/notebooks/*.ipynb``, outside ``docs_dir``)
  are added as pages under ``notebooks/`` and to the nav, rendered by mkdocs-jupyter
  without executing them; none or no folder at all leaves a page that says so.
- README.md is added as the page ``readme.md`` (links into ``docs/`` rewritten, links to
  other repository files left as text), so the reference links to its sections and
  the strict build checks those links.
- The CLI page gets every command's ``--help`` text, generated from the Typer app.
- ``NumpyProse``, a griffe extension (mkdocs.yml, mkdocstrings ``extensions``), turns
  the reStructuredText left in the numpy docstrings into markdown
  (:func:`numpy_markdown`): prose after a parameter list gets the ``Notes`` header
  numpydoc wants (instead of being read as parameters named after its words),
  definition lists and citations become markdown ones.
- Sphinx roles left in the numpy docstrings (``:func:`name```) become optional
  cross-references: a link where the name is documented, plain code otherwise.
"""

from __future__ import annotations

import html
import json
import os
import re
import tomllib
from pathlib import Path

import griffe
from mkdocs.plugins import event_priority
from mkdocs.structure.files import File

ROOT = Path(__file__).resolve().parent.parent
# RAYPATH_DOCS_NOTEBOOKS: another folder of notebooks (tests/test_docs.py)
NOTEBOOKS = Path(os.environ.get("RAYPATH_DOCS_NOTEBOOKS") or ROOT / "validation" / "notebooks")
NOTEBOOKS_PAGE = "notebooks.md"
CLI_MARKER = "<!-- raypath-cli-help -->"
NOTEBOOKS_MARKER = "<!-- raypath-notebooks -->"
LAYOUT = ROOT / "build" / "docs-src"


def _link(link: Path, target: Path) -> None:
    if link.is_symlink() and Path(os.readlink(link)) == target:
        return
    if link.is_symlink():
        link.unlink()
    try:
        link.symlink_to(target, target_is_directory=target.is_dir())
    except FileExistsError:  # another build made it at the same moment
        pass


def _mirror_layout() -> None:
    """``build/docs-src/raypath/...``: the installed package tree, as links to the source."""
    with open(ROOT / "pyproject.toml", "rb") as f:
        package_dir = tomllib.load(f)["tool"]["setuptools"]["package-dir"]
    for name in sorted(package_dir, key=lambda n: n.count(".")):
        source, here = ROOT / package_dir[name], LAYOUT.joinpath(*name.split("."))
        mapped = {n.split(".")[name.count(".") + 1] for n in package_dir
                  if n.startswith(name + ".")}
        if not mapped:
            _link(here, source)
            continue
        here.mkdir(parents=True, exist_ok=True)   # a package with mapped sub-packages
        wanted = {c.name for c in source.iterdir() if c.name != "__pycache__"} | mapped
        for child in source.iterdir():
            if child.name not in mapped and child.name != "__pycache__":
                _link(here / child.name, child)
        for stale in here.iterdir():             # a file removed from the source since
            if stale.is_symlink() and stale.name not in wanted:
                stale.unlink(missing_ok=True)


def _notebooks() -> list[Path]:
    return sorted(NOTEBOOKS.glob("*.ipynb")) if NOTEBOOKS.is_dir() else []


def _nb_uri(path: Path) -> str:
    """The notebook's page, under the notebooks folder's own name (``notebooks/``)."""
    return f"{NOTEBOOKS.name}/{path.name}"


def _title(path: Path) -> str:
    """The notebook's first markdown heading, else its file name."""
    try:
        cells = json.loads(path.read_text(encoding="utf-8")).get("cells", [])
    except (OSError, ValueError):
        cells = []
    for cell in cells:
        if cell.get("cell_type") == "markdown":
            source = "".join(cell.get("source", []))
            for line in source.splitlines():
                if line.startswith("#"):
                    return line.lstrip("#").strip()
    return path.stem.replace("_", " ")


@event_priority(100)  # before mkdocstrings reads its handler's paths
def on_config(config):
    """Mirror the import layout; put the notebooks present now under the nav."""
    _mirror_layout()
    entries = [{_title(nb): _nb_uri(nb)} for nb in _notebooks()]
    for item in config.nav or []:
        if isinstance(item, dict):
            for key, value in item.items():
                if value == NOTEBOOKS_PAGE:
                    item[key] = [{"Overview": NOTEBOOKS_PAGE}, *entries] if entries else value
    return config


@event_priority(100)  # before mkdocs-jupyter wraps the .ipynb files it finds
def on_files(files, config):
    for nb in _notebooks():
        # a real File (src_dir + src_uri), not File.generated: mkdocs-jupyter's wrapper
        # recomputes abs_src_path from src_dir
        files.append(File(_nb_uri(nb), str(NOTEBOOKS.parent), config.site_dir,
                          config.use_directory_urls))
    files.append(File.generated(config, "readme.md", content=_readme()))
    return files


_MD_LINK = re.compile(r"(!?)\[([^\]\n]*)\]\(([^)\s]+)\)")


def _readme() -> str:
    """README.md as a page of the site: its links into docs/ made relative to docs/, its
    links to other files of the repository (not part of the site) left as their text."""
    def relink(match: re.Match) -> str:
        bang, text, target = match.groups()
        if target.startswith("docs/"):
            return f"{bang}[{text}]({target[len('docs/'):]})"
        if target.startswith("#") or re.match(r"^[a-z][a-z0-9+.-]*:", target):
            return match[0]
        return text
    return _MD_LINK.sub(relink, (ROOT / "README.md").read_text(encoding="utf-8"))


def _cli_help() -> str:
    from typer.main import get_command

    from raypath.cli.app import app

    group = get_command(app)
    root = group.make_context("raypath", [], resilient_parsing=True, max_content_width=76,
                              terminal_width=76)
    parts = ["## raypath", "", "```text", group.get_help(root).rstrip(), "```", ""]
    for name in group.list_commands(root):
        command = group.get_command(root, name)
        ctx = command.make_context(name, [], parent=root, resilient_parsing=True)
        parts += [f"## raypath {name}", "", "```text", command.get_help(ctx).rstrip(),
                  "```", ""]
    return "\n".join(parts)


def on_page_markdown(markdown, page, config, files):
    if CLI_MARKER in markdown:
        markdown = markdown.replace(CLI_MARKER, _cli_help())
    if NOTEBOOKS_MARKER in markdown:
        found = _notebooks()
        listing = "\n".join(f"- [{_title(nb)}]({_nb_uri(nb)})" for nb in found) \
            if found else "*No notebook in `validation/notebooks/` yet.*"
        markdown = markdown.replace(NOTEBOOKS_MARKER, listing)
    return markdown


_ROLE = re.compile(r":(?:py:)?(func|class|meth|mod|data|attr|exc|obj|const):<code>([^<]+)</code>")


def _short_names() -> dict[str, str]:
    """Public short name -> defining module path, from raypath._EXPORTS."""
    from raypath import _EXPORTS

    return {name: f"{module}.{attribute}" for name, (module, attribute) in _EXPORTS.items()}


def on_page_content(content, page, config, files):
    if ":<code>" not in content:
        return content
    short = _short_names()
    here = set(re.findall(r'id="(raypath\.[\w.]+)"', content))   # objects on this page

    def link(match: re.Match) -> str:
        target = html.unescape(match[2]).strip()
        shown = target
        if target.startswith("~"):
            target = target[1:]
            shown = target.rsplit(".", 1)[-1]
        head, _, rest = target.partition(".")
        if not target.startswith("raypath."):
            on_page = [i for i in here if i.endswith("." + target)]
            if len(on_page) == 1:
                target = on_page[0]
            elif head in short:
                target = short[head] + (f".{rest}" if rest else "")
        return (f'<autoref identifier="{html.escape(target)}" optional>'
                f"<code>{html.escape(shown)}</code></autoref>")

    return _ROLE.sub(link, content)


_NAMED_ITEMS = {"parameters", "other parameters", "attributes"}
_ITEM_SECTIONS = _NAMED_ITEMS | {"returns", "yields", "receives", "raises", "warns", "methods",
                                 "functions", "classes", "modules", "type aliases",
                                 "type parameters", "examples"}
_ITEM = re.compile(r"^\*{0,2}\w+(\s*,\s*\*{0,2}\w+)*\s*(:.*)?$")
_LIST = re.compile(r"^([-*+]|\d+[.)])\s")
_CITATION = re.compile(r"^\.\. \[(\w+)\]\s*")


def _is_dash(line: str) -> bool:
    return bool(line.strip()) and set(line.strip()) == {"-"}


def _top(line: str) -> bool:
    return bool(line.strip()) and not line[0].isspace()


def numpy_markdown(text: str) -> str:
    """The reStructuredText left in a numpy docstring, as the markdown it means.

    - Prose after the items of a Parameters/Attributes section gets a ``Notes`` header
      (otherwise its words are read as parameter names).
    - A definition list (a term of up to three lines, its body indented below it, no
      blank line between) becomes a markdown one (``Term`` / ``:   body``).
    - Citations (``.. [1] text``) become list items ``[1] text``.

    Item sections (parameters, returns, ...) and code fences are left as they are.
    """
    lines = text.split("\n")
    out: list[str] = []
    section = None
    fence = False
    i = 0
    while i < len(lines):
        line, stripped = lines[i], lines[i].strip()
        nxt = lines[i + 1] if i + 1 < len(lines) else ""
        if stripped.startswith("```") or fence:
            fence = fence != stripped.startswith("```")
            out.append(line)
            i += 1
            continue
        if stripped and not _is_dash(line) and _is_dash(nxt):
            section = stripped.lower()
            out += [line, nxt]
            i += 2
            continue
        starts = (i == 0 or not lines[i - 1].strip() or not _top(lines[i - 1])
                  or _is_dash(lines[i - 1]))
        if (section in _NAMED_ITEMS and _top(line) and starts and not _ITEM.match(stripped)):
            out += ["Notes", "-----"]
            section = "notes"
        if section not in _ITEM_SECTIONS and (m := _CITATION.match(line)):
            out.append(f"- \\[{m[1]}\\] {line[m.end():]}")
            i += 1
            continue
        if section in _ITEM_SECTIONS or not _top(line) or not starts:
            out.append(line)
            i += 1
            continue
        j = i + 1       # the term: unindented lines (lines[i + 1] is no dash line)
        while j < len(lines) and _top(lines[j]) and not (j + 1 < len(lines)
                                                         and _is_dash(lines[j + 1])):
            j += 1
        k = j
        while k < len(lines) and (not lines[k].strip() or lines[k][0].isspace()):
            k += 1
        body = lines[j:k]
        while body and not body[-1].strip():
            body.pop()
        term = lines[i:j]
        if (not body or not body[0].strip() or len(term) > 3 or _LIST.match(line)
                or any("   " in t.strip() or t.startswith("==") for t in term)
                or term[-1].rstrip().endswith("::") or line.startswith(">>>")):
            out.append(line)
            i += 1
            continue
        indent = min(len(b) - len(b.lstrip()) for b in body if b.strip())
        body = [b[indent:] for b in body]
        if out and out[-1].strip() and not _is_dash(out[-1]):
            out.append("")
        out.append(" ".join(t.strip() for t in term))
        out.append(":   " + body[0])
        out += [f"    {b}" if b.strip() else "" for b in body[1:]]
        out.append("")
        i = i + len(term) + len(body)
    return "\n".join(out)


class NumpyProse(griffe.Extension):
    """Griffe extension: :func:`numpy_markdown` on every docstring, before it is parsed."""

    def on_instance(self, *, obj, **kwargs) -> None:
        if obj.docstring is not None:
            obj.docstring.value = numpy_markdown(obj.docstring.value)
