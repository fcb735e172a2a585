"""Links from the Markdown pages to the repository's other Markdown files (`../README.md`,
`../benchmarks/README.md`): outside the Sphinx source folder, so myst-parser finds no such
document and warns. This post-transform, run just before myst's own resolver, turns each such
link whose file exists into a plain link to that file, relative to the page being written (in
the repository's `build/docs`, the file itself). A link to a file that does not exist is left
to myst, which warns: `make docs` (``-W``) fails on it.
"""
from __future__ import annotations

import os
import re
from pathlib import Path

from docutils import nodes
from sphinx import addnodes
from sphinx.transforms.post_transforms import SphinxPostTransform

SUFFIXES = (".md", ".rst", "")


def github_slug(heading: str) -> str:
    """A Markdown heading's anchor as GitHub makes it (and so myst, `myst_heading_slug_func`):
    lower case, markup and punctuation dropped (underscores and hyphens kept), spaces as hyphens.
    `A trial's life` -> `a-trials-life`."""
    text = re.sub(r"\[([^\]]*)\]\([^)]*\)", r"\1", heading.strip().lower())
    text = re.sub(r"[`*]|<[^>]+>", "", text)
    return re.sub(r"[^\w\- ]", "", text).replace(" ", "-")


class RepositoryLinks(SphinxPostTransform):
    default_priority = 8          # myst's MystReferenceResolver runs at 9

    def run(self, **kwargs) -> None:
        srcdir = Path(self.env.srcdir)
        root = srcdir.parent
        for node in list(self.document.findall(addnodes.pending_xref)):
            if node.get("reftype") != "myst" or node.get("refdomain") != "doc":
                continue
            target = node["reftarget"]
            if target in self.env.all_docs:
                continue
            base = Path(target) if os.path.isabs(target) else srcdir / target
            file = next((Path(str(base) + s) for s in SUFFIXES if Path(str(base) + s).is_file()), None)
            if file is None or root not in file.resolve().parents:
                continue
            page_dir = Path(self.app.outdir) / Path(self.env.docname).parent
            uri = os.path.relpath(file.resolve(), page_dir.resolve())
            if node.get("reftargetid"):
                uri += "#" + node["reftargetid"]
            link = nodes.reference("", "", internal=False, refuri=uri)
            link += node.children
            node.replace_self(link)


def setup(app):
    app.add_post_transform(RepositoryLinks)
    return {"version": "1", "parallel_read_safe": True, "parallel_write_safe": True}
