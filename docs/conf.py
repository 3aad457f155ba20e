"""Sphinx configuration of the rotorfdi-bench documentation.

Build (CI does the same, warnings as errors): ``sphinx-build -W -b html docs <outdir>``;
needs the optional extra ``docs``.
"""

import re
from pathlib import Path

from rotorfdi_bench import __version__

project = "rotorfdi-bench"
author = "rotorfdi-bench developers"
copyright = "rotorfdi-bench developers, MIT license"  # noqa: A001 - Sphinx's name
release = __version__
version = __version__

extensions = ["sphinx.ext.autodoc", "sphinx.ext.mathjax", "numpydoc", "myst_parser"]
source_suffix = {".rst": "restructuredtext", ".md": "markdown"}
root_doc = "index"
exclude_patterns = ["_build"]

# autodoc: members in the source order, type hints in the signature only
autodoc_member_order = "bysource"
autodoc_typehints = "signature"
autodoc_default_options = {"show-inheritance": False}
# names that two modules define: annotations mean the one the code imports
autodoc_type_aliases = {"DesignKit": "rotorfdi_bench.detectors.kit.DesignKit",
                        "Unbalance": "rotorfdi_bench.physics.components.Unbalance"}

# numpydoc: render the sections; the member tables would repeat autodoc's members
numpydoc_show_class_members = False
numpydoc_class_members_toctree = False
numpydoc_xref_param_type = False
# numpydoc validation (warnings, so errors under -W): the structural checks - unknown or
# misordered sections, documented parameters that do not exist or lack a type, missing
# Yields of generators, double blank lines. (Not yet: every parameter documented, PR01,
# and the stylistic checks.)
numpydoc_validation_checks = {"GL03", "GL06", "GL07", "PR02", "PR04", "YD01"}

# MyST: the README's sections start at level 2 and are included below a page title
myst_heading_anchors = 3
suppress_warnings = ["myst.header"]
# Two modules define DesignKit (the detectors' Protocol and the episodes' implementation)
# and Unbalance: an unqualified name in a signature has two targets; Sphinx links the
# first (without nitpicky mode "ref.python" only reports such ambiguities).
suppress_warnings.append("ref.python")

html_theme = "alabaster"
html_title = f"rotorfdi-bench {__version__}"


# -- the README's sections as pages ---------------------------------------------------
# In a page, the line ``<!-- readme-section: TITLE -->`` is replaced by the README
# section "## TITLE" (``(introduction)``: the text before the first section) when Sphinx
# reads it, so the README stays the one source. Links in the README are relative to the
# repository root: ``docs/X.md`` becomes a link to that page, links to other repository
# files become their path in code font (they are not part of the documentation).
_README = Path(__file__).resolve().parents[1] / "README.md"
_MARKER = re.compile(r"^<!-- readme-section: (.+?) -->$", re.MULTILINE)  # a line of its own
_LINK = re.compile(r"\[([^\]]+)\]\(((?!https?:|#)[^)\s]+)\)")


def readme_sections(text: str) -> dict[str, str]:
    """``{title: body}`` of the README's ``## `` sections, ``(introduction)`` first."""
    parts = re.split(r"^## (.+)$", text, flags=re.MULTILINE)
    sections = {"(introduction)": parts[0]}
    for title, body in zip(parts[1::2], parts[2::2], strict=True):
        sections[title.strip()] = f"# {title.strip()}\n{body}"
    return sections


def _relink(match: re.Match, depth: int) -> str:
    label, target = match.groups()
    if target.startswith("docs/") and target.endswith(".md"):
        return f"[{label}]({'../' * depth}{target[len('docs/'):]})"
    return f"{label} (`{target}`)"


def _fill_readme_section(app, docname: str, source: list[str]) -> None:
    found = _MARKER.search(source[0])
    if not found:
        return
    sections = readme_sections(_README.read_text())
    title = found.group(1)
    if title not in sections:
        raise ValueError(f"{docname}: README has no section '## {title}' "
                         f"(it has {sorted(sections)})")
    depth = docname.count("/")
    text = _LINK.sub(lambda m: _relink(m, depth), sections[title])
    source[0] = source[0].replace(found.group(0), text, 1)


_MARKDOWN_HEADING = re.compile(r"^## \S")


def _markdown_docstring_as_literal(app, what, name, obj, options, lines) -> None:
    """Gymnasium-style docstrings (Markdown ``## Heading`` sections) shown verbatim.

    The environments follow Gymnasium's convention of Markdown docstrings, which are
    not reStructuredText; they are rendered as a literal block instead of misparsed.
    """
    if any(_MARKDOWN_HEADING.match(line) for line in lines):
        lines[:] = ["Gymnasium-style documentation (Markdown):", "", ".. code-block:: markdown",
                    ""] + ["   " + line for line in lines]


# -- API pages: one automodule per module, from the package tree -----------------------
# In an API page, the comment ``.. api-modules: PACKAGE`` is replaced by an
# ``automodule`` for PACKAGE and every module below it, so a new module is documented
# without editing the docs. Package ``__init__`` modules show their docstring only (their
# names are documented where they are defined); names a module re-exports from another
# module are excluded (documented once, at home).
_PACKAGE_DIR = Path(__file__).resolve().parents[1] / "rotorfdi_bench"
_API_MARKER = re.compile(r"^\.\. api-modules: (\S+)\n(?:   .*\n)*", re.MULTILINE)


def package_modules(package: str) -> list[str]:
    """Dotted names of ``package`` and every module below it (``__main__`` excluded)."""
    base = _PACKAGE_DIR.parent
    start = base.joinpath(*package.split("."))
    out = []
    for path in sorted(start.rglob("*.py")):
        parts = list(path.relative_to(base).with_suffix("").parts)
        if parts[-1] == "__main__":
            continue
        out.append(".".join(parts[:-1] if parts[-1] == "__init__" else parts))
    return sorted(set(out), key=lambda m: (m != package, m))


def _automodule(name: str) -> str:
    import importlib

    module = importlib.import_module(name)
    if Path(module.__file__).name == "__init__.py":
        options = ["   :no-members:"]
    else:
        foreign = sorted(n for n in getattr(module, "__all__", ())
                         if callable(getattr(module, n, None))
                         and getattr(getattr(module, n), "__module__", name) != name)
        options = ["   :members:"] + ([f"   :exclude-members: {', '.join(foreign)}"]
                                      if foreign else [])
    title = f"``{name}``"
    return "\n".join([title, "-" * len(title), "", f".. automodule:: {name}", *options, ""])


def _fill_api_page(app, docname: str, source: list[str]) -> None:
    found = _API_MARKER.search(source[0])
    if found:
        body = "\n".join(_automodule(m) for m in package_modules(found.group(1)))
        source[0] = source[0].replace(found.group(0), body + "\n", 1)


# -- numpydoc: its docstring template compiled once per build --------------------------
# numpydoc's ``get_doc_object`` (1.11) builds a new Jinja environment and compiles its
# template for every docstring (1465 times here: 13 % of the build). ``numpydoc.setup``
# takes the function as a parameter (``get_doc_object_``) and keeps it in a module
# global; the one set below differs only in keeping the compiled template per builder.
# The rendered pages are byte-identical with and without it (checked when it was added).
_NUMPYDOC_TEMPLATES: dict = {}


def _get_doc_object_one_template(obj, what=None, doc=None, config=None, builder=None,
                                 **kwargs):
    import numpydoc.docscrape as docscrape
    import numpydoc.docscrape_sphinx as docscrape_sphinx
    from jinja2 import FileSystemLoader
    from jinja2.sandbox import SandboxedEnvironment
    from sphinx.jinja2glue import BuiltinTemplateLoader

    if kwargs:  # a numpydoc that passes more than 1.11 does: its own function
        return docscrape_sphinx.get_doc_object(obj, what=what, doc=doc, config=config,
                                               builder=builder, **kwargs)
    key = id(builder)  # the builder is kept with its template: the id stays its own
    if key not in _NUMPYDOC_TEMPLATES:
        dirs = [str(Path(docscrape_sphinx.__file__).parent / "templates")]
        if builder is not None:
            loader = BuiltinTemplateLoader()
            loader.init(builder, dirs=dirs)
        else:
            loader = FileSystemLoader(dirs)
        env = SandboxedEnvironment(loader=loader)
        _NUMPYDOC_TEMPLATES[key] = (builder, env.get_template("numpydoc_docstring.rst"))
    config = {} if config is None else config
    config["template"] = _NUMPYDOC_TEMPLATES[key][1]
    return docscrape.get_doc_object(
        obj, what=what, doc=doc, config=config, class_doc=docscrape_sphinx.SphinxClassDoc,
        func_doc=docscrape_sphinx.SphinxFunctionDoc, obj_doc=docscrape_sphinx.SphinxObjDoc)


def _keep_numpydoc_template() -> None:
    """Install :func:`_get_doc_object_one_template` where numpydoc's setup keeps its
    function, for the numpydoc version it was checked against only (another version
    builds with its own, uncached one)."""
    import numpydoc
    import numpydoc.numpydoc as numpydoc_ext

    if getattr(numpydoc, "__version__", "").startswith("1.11.") and hasattr(
            numpydoc_ext, "get_doc_object"):
        numpydoc_ext.get_doc_object = _get_doc_object_one_template


def setup(app):
    _keep_numpydoc_template()
    app.connect("source-read", _fill_readme_section)
    app.connect("source-read", _fill_api_page)
    # before numpydoc (priority 500) parses the docstring
    app.connect("autodoc-process-docstring", _markdown_docstring_as_literal, priority=400)
