"""MkDocs hooks of the documentation site (``mkdocs.yml``: ``hooks``).

- The notebooks live in ``notebooks/`` at the repository root (where the test suite runs them),
  outside ``docs/``: :func:`on_files` adds them to the site's files as
  ``notebooks/<name>.ipynb`` before mkdocs-jupyter turns ``.ipynb`` files into pages, so they are
  rendered from the one copy in the repository (nothing copied into ``docs/``, never modified).
- The model cards live beside the weights they describe and are included into
  ``docs/model-cards/`` pages with ``pymdownx.snippets``. A docs page that links to a card's
  file (``../datr_tools/data/mmrecon/MODEL_CARD.md``, a link that works when the page is read
  in the repository) gets the link turned into one to the card's page on the site
  (:func:`on_page_markdown`); links to ``../notebooks/<name>.ipynb`` likewise point to the
  notebook's page.
- Each ``docs/api/<package>.md`` names the package's modules one by one; :func:`on_files`
  warns (which fails ``mkdocs build --strict``) when a module of the package is missing from its
  page, so a new module cannot go undocumented.
"""

from __future__ import annotations

import posixpath
import re
from pathlib import Path

from mkdocs.plugins import event_priority, get_plugin_logger
from mkdocs.structure.files import File

log = get_plugin_logger("datr_docs")

NOTEBOOK_FOLDER = "notebooks"
PACKAGE = "datr_tools"
# Repository files shown on the site as pages of their own: file (from the repository root) -> page.
INCLUDED_FILES = {
    "datr_tools/data/mmrecon/MODEL_CARD.md": "model-cards/mm-recon.md",
    "datr_tools/data/segmenter/MODEL_CARD.md": "model-cards/segmenter.md",
    "datr_tools/data/crown/MODEL_CARD.md": "model-cards/crown.md",
    "datr_tools/data/ownership/MODEL_CARD.md": "model-cards/ownership.md",
}
LINK = re.compile(r"\]\(([^)\s#]+)(#[^)\s]*)?\)")


def _root(config) -> Path:
    return Path(config["config_file_path"]).resolve().parent


def _package_modules(root: Path, package: str) -> list[str]:
    """Dotted names of the public modules of ``datr_tools.<package>`` (subpackages' modules included)."""
    folder = root / PACKAGE / package
    names = []
    for path in sorted(folder.rglob("*.py")):
        parts = path.relative_to(root).with_suffix("").parts
        if path.name == "__init__.py" or any(part.startswith("_") for part in parts):
            continue
        names.append(".".join(parts))
    return names


def _check_api_pages(root: Path, docs_dir: Path) -> None:
    for page in sorted((docs_dir / "api").glob("*.md")):
        package = page.stem
        if not (root / PACKAGE / package).is_dir():
            continue  # a module page (datr_tools.pipeline)
        text = page.read_text(encoding="utf-8")
        documented = set(re.findall(r"^::: (\S+)\s*$", text, flags=re.MULTILINE))
        for module in _package_modules(root, package):
            if module not in documented:
                log.warning(
                    "docs/api/%s does not document the module %s: add '::: %s' to it", page.name, module, module
                )


@event_priority(100)  # before mkdocs-jupyter's on_files (default priority 0), which converts .ipynb files
def on_files(files, config):
    root = _root(config)
    _check_api_pages(root, Path(config["docs_dir"]))
    for notebook in sorted((root / NOTEBOOK_FOLDER).glob("*.ipynb")):
        uri = f"{NOTEBOOK_FOLDER}/{notebook.name}"
        if files.get_file_from_path(uri) is None:
            files.append(
                File(
                    uri, src_dir=str(root), dest_dir=config["site_dir"], use_directory_urls=config["use_directory_urls"]
                )
            )
    return files


def on_page_markdown(markdown, page, config, files):
    docs_dir = Path(config["docs_dir"]).resolve()
    root = _root(config)
    if not page.file.abs_src_path or not Path(page.file.abs_src_path).resolve().is_relative_to(docs_dir):
        return markdown
    page_dir = posixpath.dirname(page.file.src_uri)
    docs_from_root = docs_dir.relative_to(root).as_posix()

    def rewrite(match):
        target, anchor = match.group(1), match.group(2) or ""
        if "://" in target:
            return match.group(0)
        from_root = posixpath.normpath(posixpath.join(docs_from_root, page_dir, target))
        site_page = INCLUDED_FILES.get(from_root)
        if site_page is None and posixpath.dirname(from_root) == NOTEBOOK_FOLDER and from_root.endswith(".ipynb"):
            site_page = from_root  # on_files adds notebooks/<name>.ipynb under the same path
        if site_page is None:
            return match.group(0)
        return f"]({posixpath.relpath(site_page, page_dir or '.')}{anchor})"

    return LINK.sub(rewrite, markdown)
