"""``.. package_modules:: drake_avic.systems``: one section per module of a package, each an
``automodule`` of its members, found by walking the package when the docs are built.

The API pages list no module by hand, so a module added or removed under drake_avic/ is in
the reference at the next build without an edit of docs/. A package's own ``__init__`` is
documented by its docstring only (its re-exports are documented where they are defined).
Without ``:recursive:`` the package's modules only (its sub-packages have pages of their own);
with it, every sub-package and module below. ``:exclude: a, b`` leaves modules out by name.
"""
from __future__ import annotations

import importlib
import pkgutil

from docutils import nodes
from docutils.parsers.rst import directives
from docutils.statemachine import StringList
from sphinx.util.docutils import SphinxDirective
from sphinx.util.nodes import nested_parse_with_titles


def submodules(package: str, recursive: bool) -> list[tuple[str, bool]]:
    """(module name, is a package) under `package`, sorted; the package itself not included."""
    path = importlib.import_module(package).__path__
    found = pkgutil.walk_packages(path, package + ".") if recursive else pkgutil.iter_modules(path, package + ".")
    return sorted((info.name, info.ispkg) for info in found)


class PackageModules(SphinxDirective):
    required_arguments = 1
    option_spec = {"recursive": directives.flag, "exclude": directives.unchanged}

    def run(self) -> list[nodes.Node]:
        package = self.arguments[0]
        excluded = {name.strip() for name in self.options.get("exclude", "").split(",") if name.strip()}
        lines = []
        recursive = "recursive" in self.options
        for name, is_package in submodules(package, recursive):
            if name in excluded or is_package and not recursive:
                continue
            lines += [f"``{name}``", "-" * (len(name) + 4), "", f".. automodule:: {name}"]
            if not is_package:
                lines += ["   :members:", "   :undoc-members:", "   :show-inheritance:"]
            lines.append("")
        container = nodes.container()
        nested_parse_with_titles(self.state, StringList(lines, source=f"<package_modules {package}>"), container)
        return container.children


def setup(app):
    app.add_directive("package_modules", PackageModules)
    return {"version": "1", "parallel_read_safe": True, "parallel_write_safe": True}
