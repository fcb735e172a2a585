"""Sphinx configuration: the API reference (autodoc, as Drake's own docs) and the docs/*.md
pages (myst-parser). Built by `make docs` into build/docs; tests/unit/test_docs.py builds it
with warnings as errors."""
from __future__ import annotations

import re
import sys
from pathlib import Path

from sphinx.ext.napoleon import Config as NapoleonConfig
from sphinx.ext.napoleon.docstring import NumpyDocstring

HERE = Path(__file__).resolve().parent
sys.path[:0] = [str(HERE / "_ext"), str(HERE.parent)]

project = "drake-avic"
author = "drake-avic contributors"
copyright = "drake-avic contributors, BSD-3-Clause"

extensions = [
    "sphinx.ext.autodoc",
    "myst_parser",
    "pydrake_system",     # _ext/pydrake_system.py: the `.. pydrake_system::` port blocks
    "package_modules",    # _ext/package_modules.py: one section per module of a package
    "repo_links",         # _ext/repo_links.py: links to the repository's other .md files
]

source_suffix = {".rst": "restructuredtext", ".md": "markdown"}
root_doc = "index"
exclude_patterns = ["_build", "_ext", "images/*.md"]

# The docstrings write `name` for code, as the Markdown pages do.
default_role = "code"

autodoc_default_options = {"member-order": "bysource"}
autodoc_typehints = "signature"
autodoc_class_signature = "separated"
autoclass_content = "both"          # a class's docstring, then its __init__'s
autodoc_inherit_docstrings = False  # not pydrake's C++ docs for a LeafSystem without its own
# NumPy-style sections ("Parameters" over a line of dashes) read with napoleon's parser, called
# from `_numpy_sections` below rather than as the extension: the extension would also read a
# data docstring's first "text: more" as "type: description".
NAPOLEON = NapoleonConfig(napoleon_use_param=False, napoleon_use_rtype=False)   # types as text, not links

# Links between the Markdown pages keep their GitHub form, `formats.md#plausibility-limits`.
myst_heading_anchors = 3
myst_heading_slug_func = "repo_links.github_slug"
myst_enable_extensions: list[str] = []   # plain CommonMark + tables, as GitHub shows the pages

html_theme = "alabaster"
html_title = "drake-avic"
html_static_path: list[str] = []


def _skip_foreign(app, what, name, obj, skip, options):
    """Leave out members a base class generates in ours (scikit-learn's `set_*_request`)."""
    if getattr(obj, "__module__", None) and str(obj.__module__).startswith("sklearn."):
        return True
    return None


# The docstrings are plain text with `code` spans, as the Markdown pages: |F| is a norm, not a
# substitution, and `weights_` (scikit-learn's fitted attributes) not a link. Outside code
# spans and literal blocks those two characters are escaped before reST reads them.
_CODE = re.compile(r"(``.*?``|`[^`]*`)")
_NORM_BAR = re.compile(r"(?<!\\)\|")
_TRAILING_UNDERSCORE = re.compile(r"(?<=[\w)\]])_(?=[\s,.;:)\]/]|$)")


def _plain(text: str) -> str:
    parts = _CODE.split(text)
    for i in range(0, len(parts), 2):   # the even parts are outside code spans
        part = _TRAILING_UNDERSCORE.sub(r"\\_", _NORM_BAR.sub(r"\\|", parts[i]))
        # `predict()`s: reST ends a code span only before a space or punctuation; "\ " joins
        if i > 0 and part[:1].isalnum():
            part = "\\ " + part
        if i + 1 < len(parts) and part[-1:].isalnum():
            part += "\\ "
        parts[i] = part
    return "".join(parts)


def _numpy_sections(app, what, name, obj, options, lines):
    if what not in ("data", "attribute", "property"):
        lines[:] = NumpyDocstring(lines, NAPOLEON, app, what, name, obj, options).lines()


def _escape_plain_text(app, what, name, obj, options, lines):
    literal_indent = None   # inside a literal block (after `::`) or a directive: left as written
    for i, line in enumerate(lines):
        indent = len(line) - len(line.lstrip())
        if literal_indent is not None:
            if not line.strip() or indent > literal_indent:
                continue
            literal_indent = None
        stripped = line.strip()
        if stripped.startswith(("+-", "+=", "| ", ".. ")) or stripped == "|":   # tables, line blocks
            if stripped.startswith(".. "):
                literal_indent = indent
            continue
        lines[i] = _plain(line)
        if stripped.endswith("::"):
            literal_indent = indent


def setup(app):
    app.connect("autodoc-skip-member", _skip_foreign)
    app.connect("autodoc-process-docstring", _numpy_sections, priority=400)
    app.connect("autodoc-process-docstring", _escape_plain_text, priority=600)
