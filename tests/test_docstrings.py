"""Documented parameters against signatures, in the way of python-control's
``control/tests/docstrings_test.py`` (issue 22).

For every public function, class (its constructor) and method defined in the physics
core (``turbineshell.core.*``) and the fault model (``turbineshell.faults``), the
numpydoc ``Parameters`` (and ``Other Parameters``) section is read and checked against
``inspect.signature``:

- every argument is documented (``self``/``cls`` and ``_private`` ones excepted;
  ``*args``/``**kwargs`` as ``*args``/``**kwargs``), and documented once;
- every documented name is an argument (no stale names after a rename);
- the order is the signature's;
- entries are numpydoc form, ``name : type`` with a space before the colon.

A dataclass may document its fields as ``Attributes`` instead of ``Parameters``: they are
checked against its constructor all the same.

Like python-control this needs no Sphinx: sections are read with a small numpydoc
reader below (numpydoc itself would bring Sphinx into the test extra). Every public
callable needs the section: there is no skip list (python-control keeps one; this
project's last entries gained their sections).
"""

from __future__ import annotations

import importlib
import inspect
import pkgutil
import re

import pytest

import turbineshell.core
import turbineshell.faults

CORE_MODULES = sorted(m.name for m in pkgutil.walk_packages(turbineshell.core.__path__,
                                                            "turbineshell.core."))
FAULT_MODULES = sorted(m.name for m in pkgutil.walk_packages(turbineshell.faults.__path__,
                                                             "turbineshell.faults."))
MODULES = ["turbineshell.core", *CORE_MODULES, "turbineshell.faults", *FAULT_MODULES]

_HEADER = re.compile(r"-{3,}")


def numpydoc_sections(doc: str) -> dict[str, list[str]]:
    """The sections of a numpydoc docstring: header -> its lines (``Summary`` first)."""
    lines = doc.splitlines()
    sections, current, i = {"Summary": []}, "Summary", 0
    while i < len(lines):
        line = lines[i]
        if (line.strip() and not line[0].isspace() and i + 1 < len(lines)
                and _HEADER.fullmatch(lines[i + 1].strip())):
            current = line.strip()
            sections.setdefault(current, [])
            i += 2
            continue
        sections[current].append(line)
        i += 1
    return sections


def documented_parameters(lines: list[str]) -> tuple[list[str], list[str]]:
    """Names in a Parameters section, in order, and the entries not in numpydoc form."""
    names, malformed = [], []
    for line in lines:
        if not line.strip() or line[0].isspace():
            continue  # a description line
        if " : " in line:
            head = line.split(" : ", 1)[0]
        elif re.match(r"^[\w*, ]+:", line):  # "name: type", python-control's "missing space"
            malformed.append(line.strip())
            head = line.split(":", 1)[0]
        else:
            head = line  # a name with no type
        names += [n.strip() for n in head.split(",") if n.strip()]
    return names, malformed


def public_callables(module):
    """``(qualified name, object carrying the docstring, function to take the signature
    of)`` for every public function, class and method defined in ``module``."""
    for name, obj in sorted(vars(module).items()):
        if name.startswith("_") or getattr(obj, "__module__", None) != module.__name__:
            continue
        if inspect.isfunction(obj):
            yield name, obj, obj
        elif inspect.isclass(obj) and not issubclass(obj, BaseException):
            init = obj.__init__ if inspect.isfunction(obj.__init__) else None
            yield name, obj, init
            for attr, member in vars(obj).items():
                if attr.startswith("_"):
                    continue
                func = member.__func__ if isinstance(member, (staticmethod, classmethod)) \
                    else member
                if inspect.isfunction(func):
                    yield f"{name}.{attr}", func, member


def signature_parameters(member) -> list[str]:
    """Arguments to document, in order (``*args`` / ``**kwargs`` with their stars)."""
    if member is None:
        return []
    func = member.__func__ if isinstance(member, (staticmethod, classmethod)) else member
    names = []
    for i, (name, par) in enumerate(inspect.signature(func).parameters.items()):
        if name.startswith("_") or (i == 0 and name in ("self", "cls")
                                    and not isinstance(member, staticmethod)):
            continue
        stars = {par.VAR_POSITIONAL: "*", par.VAR_KEYWORD: "**"}.get(par.kind, "")
        names.append(stars + name)
    return names


def parameter_problems(qualname: str, doc: str, arguments: list[str],
                       dataclass: bool = False) -> list[str]:
    """What is wrong with the documented parameters of one callable (of a dataclass:
    its fields, which may be documented as ``Attributes`` instead)."""
    sections = numpydoc_sections(doc)
    if dataclass and "Parameters" not in sections and "Attributes" in sections:
        sections["Parameters"] = sections.pop("Attributes")
    if "Parameters" not in sections and "Other Parameters" not in sections:
        return [f"{qualname}: no Parameters section for {arguments}"] if arguments else []
    names, malformed = documented_parameters(
        sections.get("Parameters", []) + sections.get("Other Parameters", []))
    problems = [f"{qualname}: '{entry}' needs a space before the colon"
                for entry in malformed]
    bare = [n.lstrip("*") for n in names]
    wanted = [a.lstrip("*") for a in arguments]
    problems += [f"{qualname}: '{a}' not documented" for a in wanted if a not in bare]
    problems += [f"{qualname}: '{n}' documented but not an argument"
                 for n in bare if n not in wanted]
    problems += [f"{qualname}: '{n}' documented twice"
                 for n in sorted({n for n in bare if bare.count(n) > 1})]
    common = [n for n in bare if n in wanted]
    if not problems and common != [a for a in wanted if a in common]:
        problems.append(f"{qualname}: documented in the order {common}, signature {wanted}")
    return problems


def module_problems(module_name: str) -> list[str]:
    """The parameter problems of a module's public callables."""
    module = importlib.import_module(module_name)
    problems = []
    for qualname, doc_obj, member in public_callables(module):
        doc = inspect.getdoc(doc_obj) or ""
        problems += parameter_problems(qualname, doc, signature_parameters(member),
                                       dataclass=hasattr(doc_obj, "__dataclass_fields__"))
    return problems


def _module_params(names=MODULES):
    for name in names:
        yield pytest.param(name, id=name)


def test_every_module_of_the_core_is_checked():
    assert len(CORE_MODULES) >= 8
    assert {"turbineshell.core.thermal", "turbineshell.core.rules"} <= set(CORE_MODULES)


@pytest.mark.parametrize("module_name", list(_module_params()))
def test_documented_parameters_match_the_signature(module_name):
    problems = module_problems(module_name)
    assert problems == [], "\n".join(problems)


@pytest.mark.parametrize("doc, arguments, expected", [
    ("Sum.\n\nParameters\n----------\na : float\nb : float\n", ["a", "b"], []),
    ("Sum.\n\nParameters\n----------\na, b : float\n    Both.\n", ["a", "b"], []),
    ("Sum.\n\nParameters\n----------\na : float\n", ["a", "b"], ["f: 'b' not documented"]),
    ("Sum.\n\nParameters\n----------\na : float\nc : float\n", ["a"],
     ["f: 'c' documented but not an argument"]),
    ("Sum.\n\nParameters\n----------\na: float\n", ["a"],
     ["f: 'a: float' needs a space before the colon"]),
    ("Sum.\n\nParameters\n----------\nb : float\na : float\n", ["a", "b"],
     ["f: documented in the order ['b', 'a'], signature ['a', 'b']"]),
    ("Sum.\n\nParameters\n----------\na : float\na : int\n", ["a"],
     ["f: 'a' documented twice"]),
    ("Sum.\n\nParameters\n----------\n*args : float\n**kwargs\n", ["*args", "**kwargs"], []),
    ("Sum of ``a``.\n", ["a"], ["f: no Parameters section for ['a']"]),
    ("Sum.\n\nParameters\n----------\na : float\n\nReturns\n-------\nb : float\n", ["a"], []),
])
def test_the_checker_itself(doc, arguments, expected):
    assert parameter_problems("f", doc, arguments) == expected
