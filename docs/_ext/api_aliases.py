"""One object, two names: ``dqlqr.plan`` is ``dqlqr.planner.plan``.

The reference documents each public name once, where users write it (``dqlqr.plan``,
``dqlqr.LQRController``: the names of ``dqlqr.__all__``, on the Python API page), and the
modules with the rest of what they define at their own paths (the modules page). A docstring may
name an object either way (``:func:`dqlqr.planner.plan```), or by a name its module imported
(``:class:`InputError``` in a module that imports it from :mod:`dqlqr.errors`). When a Python
cross-reference finds no entry under the name it gives, this resolves it, by importing the name,
to the entry of the same object under the name it is documented by; an attribute that has no
entry of its own (a dataclass field, a property) links to its class's entry. So nitpicky builds
accept every spelling Python would, and each link lands on the one entry. What this cannot find
stays a warning (an error, with ``-W``).
"""

from __future__ import annotations

import functools
import importlib
import inspect
import re
from types import ModuleType
from typing import Any

from docutils import nodes
from sphinx.addnodes import pending_xref
from sphinx.application import Sphinx
from sphinx.environment import BuildEnvironment
from sphinx.util.nodes import make_refnode

_MISSING = object()

#: Public functions whose name is also a submodule's (the package binds the function over the
#: module): documented on the modules page, and shown without an entry on the API page.
SHADOWED = ("cost", "metrics", "optimality")


def find(name: str) -> Any:
    """The object a dotted name denotes, as Python would look it up: attributes first (so
    ``dqlqr.metrics`` is the function the package binds over its module), else the longest
    importable module and attributes of it (``dqlqr.metrics.metrics``); else ``_MISSING``."""
    parts = name.split(".")
    obj = _attributes(parts[0], parts[1:])
    if obj is not _MISSING:
        return obj
    for i in range(len(parts), 1, -1):
        found = _attributes(".".join(parts[:i]), parts[i:])
        if found is not _MISSING:
            return found
    return _MISSING


def _attributes(module: str, attrs: list[str]) -> Any:
    try:
        obj: Any = importlib.import_module(module)
    except (ImportError, ValueError):  # ValueError: an empty name
        return _MISSING
    for attr in attrs:
        obj = getattr(obj, attr, _MISSING)
        if obj is _MISSING:
            return _MISSING
    return obj


def _identifies(obj: Any) -> bool:
    """Whether ``obj`` is told apart by identity (not a number, string, bool or None)."""
    return not isinstance(obj, int | float | str | bool | bytes) and obj is not None


class Index:
    """The documented Python objects, by the identity of the object each name denotes."""

    def __init__(self, env: BuildEnvironment) -> None:
        self.objects = env.get_domain("py").objects  # type: ignore[attr-defined]
        self.by_id: dict[int, str] = {}
        for name in self.objects:
            if name.startswith("dqlqr"):
                obj = find(name)
                if obj is not _MISSING and _identifies(obj):
                    self.by_id.setdefault(id(obj), name)

    def lookup(self, name: str) -> str | None:
        if name in self.objects:
            return name
        obj = find(name)
        if obj is not _MISSING and _identifies(obj) and id(obj) in self.by_id:
            return self.by_id[id(obj)]
        owner, _, attr = name.rpartition(".")
        parent = find(owner)
        if isinstance(parent, type) and _has(parent, attr):  # a field or attribute without an
            real = self.by_id.get(id(parent))  # entry of its own: its class's
            if real is not None and f"{real}.{attr}" in self.objects:
                return f"{real}.{attr}"
            return real
        if isinstance(parent, ModuleType) and obj is not _MISSING:
            for documented in self.objects:  # a module's constant, at its definition
                if documented.endswith(f".{attr}") and find(documented) is obj:
                    return documented
            return self.by_id.get(id(parent))  # ... or without an entry of its own: its module
        return None


def resolve(
    app: Sphinx, env: BuildEnvironment, node: pending_xref, contnode: nodes.Element
) -> nodes.Element | None:
    if node.get("refdomain") != "py":
        return None
    target = node.get("reftarget", "").lstrip("~.")
    modname = node.get("py:module") or ""
    classname = node.get("py:class") or ""
    scopes = [modname]
    if modname and classname:
        scopes.append(f"{modname}.{classname}")
    # in a docstring, also where the documented object is defined: autodoc names it in the
    # node's source ("...solvers.py:docstring of dqlqr.planner.solvers.plan")
    source = str(node.source or "")
    if "docstring of " in source:
        parts = source.rpartition("docstring of ")[2].split(".")
        scopes += [".".join(parts[:i]) for i in range(1, len(parts) + 1)]
    index = getattr(env, "_dqlqr_alias_index", None)
    if index is None:
        index = Index(env)
        env._dqlqr_alias_index = index  # type: ignore[attr-defined]
    names = [target, *(f"{s}.{target}" for s in reversed(scopes) if s)]
    if "." not in target:  # a member named without its class, in its module's docstring: the
        for scope in scopes:  # member of the one class of that module that has it
            module = find(scope)
            if isinstance(module, ModuleType):
                owners = [
                    f"{scope}.{n}.{target}"
                    for n, c in vars(module).items()
                    if isinstance(c, type) and c.__module__ == scope and _has(c, target)
                ]
                names += owners if len(owners) == 1 else []
    for name in names:
        if not name.startswith("dqlqr"):
            continue
        documented = index.lookup(name)
        if documented is not None:
            entry = index.objects[documented]
            return make_refnode(
                app.builder, node["refdoc"], entry.docname, entry.node_id, contnode, documented
            )
    if _external(target, node.get("reftype", "")):
        return contnode  # another project's name: shown as written, no link (no inventories)
    return None


def _has(cls: type, name: str) -> bool:
    """Whether ``cls`` has ``name``: an attribute, a dataclass or annotated field, or one its
    docstring's ``Attributes`` section lists (set in ``__init__``)."""
    fields = getattr(cls, "__dataclass_fields__", {})
    if hasattr(cls, name) or name in fields or name in getattr(cls, "__annotations__", {}):
        return True
    doc = inspect.cleandoc(cls.__doc__ or "")
    section = re.search(r"^Attributes\n-+\n(.*?)(?=^\w[^\n]*\n-+\n|\Z)", doc, flags=re.M | re.S)
    names = re.findall(r"^(\w[\w, ]*?)(?: :.*)?$", section.group(1), flags=re.M) if section else []
    return any(name in [n.strip() for n in line.split(",")] for line in names)


def _external(target: str, reftype: str) -> bool:
    """Whether a reference names another project's module or something in it (``numpy.ndarray``,
    ``:mod:`qpsolvers```): not dqlqr's, and importable or one of the project's optional
    dependencies (:func:`optional_modules`: a site built with ``.[docs]`` alone has no
    ``qpsolvers`` or ``crocoddyl`` to import, and names them all the same)."""
    import importlib.util

    top = target.split(".")[0]
    if top.startswith("dqlqr") or not top.isidentifier():
        return False
    if "." not in target and reftype != "mod":  # an unqualified name: ours, or a typo
        return False
    if top in optional_modules():
        return True
    try:
        return importlib.util.find_spec(top) is not None
    except (ImportError, ValueError):
        return False


@functools.cache
def optional_modules() -> frozenset[str]:
    """The import names of the distributions the project's extras require (``qpsolvers``,
    ``crocoddyl``, ``mujoco``, ...), as dqlqr's installed metadata lists them: each
    distribution's name with ``-`` as ``_`` (true of every one of them)."""
    from importlib import metadata

    from packaging.requirements import Requirement

    names = set()
    for text in metadata.requires("dqlqr") or []:
        req = Requirement(text)
        if req.marker is not None and "extra" in str(req.marker):
            names.add(req.name.lower().replace("-", "_"))
    return frozenset(names)


def skip_public(
    app: Sphinx, what: str, name: str, obj: Any, skip: bool, options: Any
) -> bool | None:
    """On a module's page, leave out the public names (the Python API page documents them),
    but for those whose public name is also a module's (``dqlqr.cost``, ``dqlqr.metrics``,
    ``dqlqr.optimality``): one name cannot have two entries, so these keep theirs here."""
    import dqlqr

    if what != "module":
        return None
    for public in dqlqr.__all__:
        if public != "__version__" and obj is getattr(dqlqr, public):
            return public not in SHADOWED
    return None


#: The marker of the modules page that :func:`modules_page` replaces.
MODULES_MARKER = "<!-- every module of dqlqr, made at build time -->"


def module_names() -> list[str]:
    """Every module of the dqlqr package but the package itself, in the order of their names."""
    import pkgutil

    import dqlqr

    return sorted(m.name for m in pkgutil.walk_packages(dqlqr.__path__, "dqlqr."))


def modules_page(app: Sphinx, docname: str, source: list[str]) -> None:
    """The modules page's sections: one per module, its docstring and its members."""
    if MODULES_MARKER not in source[0]:
        return
    sections = "".join(
        f"## `{name}`\n\n```{{eval-rst}}\n.. automodule:: {name}\n   :members:\n"
        "   :undoc-members:\n   :ignore-module-all:\n```\n\n"
        for name in module_names()
    )
    source[0] = source[0].replace(MODULES_MARKER, sections)


def forget(app: Sphinx, env: BuildEnvironment, *args: Any) -> None:
    env.__dict__.pop("_dqlqr_alias_index", None)


def setup(app: Sphinx) -> dict[str, Any]:
    app.connect("missing-reference", resolve)
    app.connect("autodoc-skip-member", skip_public)
    app.connect("env-updated", forget)
    app.connect("source-read", modules_page)
    return {"parallel_read_safe": True, "parallel_write_safe": True}
