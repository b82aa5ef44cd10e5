"""mkdocs hook: the committed figures under results/ served as results/... in the site, so a page
shows them from where they are generated instead of from a copy."""

from __future__ import annotations

from pathlib import Path

from mkdocs.config.defaults import MkDocsConfig
from mkdocs.structure.files import File, Files

RESULTS = Path(__file__).resolve().parents[2] / "results"


def on_files(files: Files, config: MkDocsConfig) -> Files:
    for png in sorted(RESULTS.rglob("*.png")):
        uri = png.relative_to(RESULTS.parent).as_posix()
        files.append(File.generated(config, uri, abs_src_path=str(png)))
    return files
