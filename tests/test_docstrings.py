"""Every public object documents every parameter, numpy style (issue 10, item 20).

Public: the names of ``vibropower.__all__`` and of every public module's ``__all__`` (or
its names without a leading underscore), classes with their public methods.  A
parameter counts as documented when it is named in a ``Parameters``, ``Other
Parameters`` or (for a class) ``Attributes`` section; ``a, b : float`` documents both.
"""

from __future__ import annotations

import importlib
import inspect
import pkgutil
import re
import typing

import vibropower as vp

#: Modules exempted while work on them is in progress (none now; add a prefix such as
#: "vibropower.solvers.tree." only with a note on the issue that will close it).
PENDING: tuple[str, ...] = ()

_SECTION = re.compile(r"^(Parameters|Other Parameters|Attributes)\n-{3,}\n", re.M)


def documented(doc: str | None) -> set[str]:
    """The names a numpy-style docstring documents."""
    names: set[str] = set()
    if not doc:
        return names
    text = inspect.cleandoc(doc)
    for m in _SECTION.finditer(text):
        for line in text[m.end():].splitlines():
            if not line.strip():
                continue
            if line[0] != " ":
                if re.match(r"-{3,}$", line):  # the next section's underline
                    break
                if re.match(r"[A-Z][A-Za-z ]+$", line) and " : " not in line:
                    continue  # the next section's title: its underline ends the loop
                for name in line.split(" : ")[0].split(","):
                    names.add(name.strip().lstrip("*"))
    return names


def _modules():
    yield vp
    for info in pkgutil.walk_packages(vp.__path__, "vibropower."):
        if any(part.startswith("_") for part in info.name.split(".")[1:]):
            continue
        yield importlib.import_module(info.name)


def _public_objects():
    seen: dict[str, object] = {}
    for mod in _modules():
        names = getattr(mod, "__all__", None)
        if names is None:
            names = [n for n in vars(mod) if not n.startswith("_")]
        for n in names:
            obj = getattr(mod, n, None)
            if not (inspect.isclass(obj) or inspect.isfunction(obj)):
                continue
            if not getattr(obj, "__module__", "").startswith("vibropower"):
                continue
            seen[f"{obj.__module__}.{obj.__qualname__}"] = obj
    for qual, obj in sorted(seen.items()):
        yield qual, obj
        if inspect.isclass(obj):
            for n, member in vars(obj).items():
                f = member.__func__ if isinstance(member, (classmethod, staticmethod)) else member
                if not n.startswith("_") and inspect.isfunction(f):
                    yield f"{qual}.{n}", f


def _gaps(qual: str, obj) -> list[str]:
    if not (obj.__doc__ or "").strip():
        return ["(no docstring)"]
    if inspect.isclass(obj) and (issubclass(obj, BaseException)
                                 or typing.Protocol in getattr(obj, "__mro__", ())):
        return []
    try:
        params = inspect.signature(obj).parameters.values()
    except (TypeError, ValueError):
        return []
    docs = documented(obj.__doc__)
    if inspect.isclass(obj) and "__init__" in vars(obj):
        docs |= documented(vars(obj)["__init__"].__doc__)
    return [p.name for p in params
            if p.name not in ("self", "cls") and not p.name.startswith("_")
            and p.name not in docs]


def test_the_checker_reads_numpy_sections():
    doc = """Summary.

    Parameters
    ----------
    a, b : float
        Two.
    *args, **kwargs
        More.

    Returns
    -------
    c : float
    """
    assert documented(doc) == {"a", "b", "args", "kwargs"}


def test_every_public_parameter_is_documented():
    missing = {q: g for q, obj in _public_objects() if not q.startswith(PENDING)
               if (g := _gaps(q, obj))}
    assert not missing, "\n".join(f"{q}: {', '.join(g)}" for q, g in missing.items())


def test_public_objects_are_found():
    quals = [q for q, _ in _public_objects()]
    assert len(quals) > 250
    assert "vibropower.systems.chain.Chain.solve" in quals
    assert "vibropower.models.lumped.Mass" in quals
