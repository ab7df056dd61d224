"""Docstrings and docs that stay true: every name and path they give exists.

For every module under ``ftc/`` the docstrings (module, class, function, and the attribute
docs: a string after an assignment or a ``#:`` comment before one) are parsed with
:mod:`ast` and :mod:`tokenize`, and

* every Sphinx-style reference (``:func:``, ``:class:``, ``:meth:``, ``:mod:``, ``:data:``,
  ``:attr:``, ``:exc:``, ``:obj:``; with or without ``~``, ``ftc.``-qualified or not) and
  every double-backquoted dotted name starting with ``ftc.`` must resolve to an object: the
  module is imported and the rest looked up attribute by attribute. An unqualified name is
  looked up in the enclosing classes, then the module, then its package (a submodule or an
  attribute of the package), then ``ftc``, then the standard library or an installed
  package (``os.replace``, ``numpy.ndarray``), and last anywhere in ``ftc`` (any module's
  top level). An attribute of a class may also be a field or an instance attribute
  (annotated, or assigned as ``self.name`` in the class's code).
* no docstring (of ``ftc/``, ``bench/`` or ``tests/``) refers to an issue number: it means
  nothing to a reader of the repository; the sentence should say the thing itself.

Paths of repository files named in those docstrings, in the docstrings and comments of
``bench/`` and ``tests/``, and in ``docs/*.md`` and the README files (a ``.py``, ``.md``,
``.toml`` or ``.xml`` file under ``ftc``, ``bench``, ``tests``, ``docs``, ``validation`` or
``mjcf``) must exist, and so must the dotted ``ftc.`` names the Markdown files give in
backquotes or import in their code (``from ftc.x import a, b``).
"""

from __future__ import annotations

import ast
import builtins
import importlib
import inspect
import io
import re
import textwrap
import tokenize
from dataclasses import dataclass
from functools import cache
from pathlib import Path
from types import ModuleType
from typing import Any

import pytest

REPO = Path(__file__).resolve().parents[1]
PKG = REPO / "ftc"

ROLE = re.compile(r":(?:py:)?(func|class|meth|mod|data|attr|exc|obj):`([^`]+)`")
LITERAL = re.compile(r"``(ftc(?:\.[A-Za-z_]\w*)+)")
MD_NAME = re.compile(r"(?<![`\w])`(ftc(?:\.[A-Za-z_]\w*)+)")
MD_IMPORT = re.compile(r"^\s*from (ftc(?:\.\w+)*) import ([\w, ]+)$", re.MULTILINE)
ISSUE = re.compile(r"\bissue \d+", re.IGNORECASE)
#: A repository path: a top-level directory of the repository, then a file name with a suffix.
PATH = re.compile(
    r"(?<![\w./-])((?:ftc|bench|tests|docs|validation|mjcf)/"
    r"(?:[\w.-]+/)*[\w-]+\.(?:py|md|toml|xml))"
)

_MISSING = object()


@dataclass(frozen=True)
class Doc:
    """One docstring or ``#:`` comment: where it is and the classes enclosing it."""

    module: str
    path: Path
    line: int
    scope: tuple[str, ...]
    text: str

    def where(self, offset: int = 0) -> str:
        """``path:line`` of the character at ``offset`` in :attr:`text`."""
        return f"{self.path.relative_to(REPO)}:{self.line + self.text.count(chr(10), 0, offset)}"


def _module_name(path: Path) -> str:
    parts = list(path.relative_to(REPO).with_suffix("").parts)
    if parts[-1] == "__init__":
        parts.pop()
    return ".".join(parts)


def _py_files(root: Path) -> list[Path]:
    return sorted(p for p in root.rglob("*.py") if "__pycache__" not in p.parts)


def _docs_of(path: Path, module: str) -> list[Doc]:
    """Every docstring of a file, attribute docstrings and ``#:`` comments included."""
    src = path.read_text(encoding="utf-8")
    tree = ast.parse(src)
    out: list[Doc] = []

    def visit(node: ast.AST, scope: tuple[str, ...]) -> None:
        body = getattr(node, "body", None)
        if not isinstance(body, list):
            return
        first = body[0] if body else None
        if (
            isinstance(first, ast.Expr)
            and isinstance(first.value, ast.Constant)
            and isinstance(first.value.value, str)
        ):
            out.append(Doc(module, path, first.lineno, scope, first.value.value))
        for a, b in zip(body, body[1:], strict=False):
            if (
                isinstance(a, ast.Assign | ast.AnnAssign)
                and isinstance(b, ast.Expr)
                and isinstance(b.value, ast.Constant)
                and isinstance(b.value.value, str)
            ):
                out.append(Doc(module, path, b.lineno, scope, b.value.value))
        for child in body:
            if isinstance(child, ast.ClassDef):
                visit(child, (*scope, child.name))
            elif isinstance(child, ast.FunctionDef | ast.AsyncFunctionDef):
                visit(child, scope)

    visit(tree, ())
    # "#:" comments document the assignment below them; their scope is the class they sit
    # in, found from the indentation of the enclosing class definitions.
    classes = [
        (n.lineno, n.end_lineno or n.lineno, n.name)
        for n in ast.walk(tree)
        if isinstance(n, ast.ClassDef)
    ]
    for tok in tokenize.generate_tokens(io.StringIO(src).readline):
        if tok.type == tokenize.COMMENT and tok.string.startswith("#:"):
            line = tok.start[0]
            scope = tuple(name for lo, hi, name in sorted(classes) if lo < line <= hi)
            out.append(Doc(module, path, line, scope, tok.string[2:]))
    return out


@cache
def ftc_docs() -> tuple[Doc, ...]:
    docs: list[Doc] = []
    for path in _py_files(PKG):
        docs.extend(_docs_of(path, _module_name(path)))
    return tuple(docs)


@cache
def ftc_modules() -> tuple[str, ...]:
    return tuple(_module_name(p) for p in _py_files(PKG))


def _import(name: str) -> ModuleType | None:
    try:
        return importlib.import_module(name)
    except ImportError:
        return None


@cache
def _instance_attributes(cls: type) -> frozenset[str]:
    """Fields and ``self.x`` attributes of a class and its bases defined in ftc."""
    names: set[str] = set()
    for klass in cls.__mro__:
        names.update(getattr(klass, "__annotations__", {}))
        names.update(getattr(klass, "__dataclass_fields__", {}))
        slots = getattr(klass, "__slots__", ())
        names.update([slots] if isinstance(slots, str) else slots)
        if not klass.__module__.startswith("ftc"):
            continue
        try:
            tree = ast.parse(textwrap.dedent(inspect.getsource(klass)))
        except (OSError, TypeError, SyntaxError):
            continue
        for node in ast.walk(tree):
            targets: list[ast.expr] = []
            if isinstance(node, ast.Assign):
                targets = node.targets
            elif isinstance(node, ast.AnnAssign | ast.AugAssign):
                targets = [node.target]
            for t in targets:
                for e in ast.walk(t):
                    if (
                        isinstance(e, ast.Attribute)
                        and isinstance(e.value, ast.Name)
                        and e.value.id == "self"
                    ):
                        names.add(e.attr)
    return frozenset(names)


def _getattr_path(obj: Any, parts: list[str]) -> Any:
    """Follow ``parts`` from ``obj``; a module's missing attribute may be a submodule."""
    for i, part in enumerate(parts):
        nxt = getattr(obj, part, _MISSING)
        if nxt is _MISSING and isinstance(obj, ModuleType):
            nxt = _import(f"{obj.__name__}.{part}") or _MISSING
        if nxt is _MISSING and isinstance(obj, type) and i == len(parts) - 1:
            if part in _instance_attributes(obj):
                return True
        if nxt is _MISSING:
            return _MISSING
        obj = nxt
    return obj


def _resolve_absolute(name: str) -> bool:
    parts = name.split(".")
    for n in range(len(parts), 0, -1):
        mod = _import(".".join(parts[:n]))
        if mod is not None:
            return _getattr_path(mod, parts[n:]) is not _MISSING
    return False


def resolves(name: str, doc: Doc) -> bool:
    """Whether a referenced name exists, looked up as Sphinx would from ``doc``."""
    name = name.strip()
    if name.startswith("ftc."):
        return _resolve_absolute(name)
    parts = name.lstrip(".").split(".")
    module = importlib.import_module(doc.module)
    starts: list[Any] = []
    for depth in range(len(doc.scope), 0, -1):
        cls = _getattr_path(module, list(doc.scope[:depth]))
        if cls is not _MISSING:
            starts.append(cls)
    starts.append(module)
    package = doc.module if doc.path.name == "__init__.py" else doc.module.rpartition(".")[0]
    while package:
        starts.append(importlib.import_module(package))
        package = package.rpartition(".")[0]
    if any(_getattr_path(s, parts) is not _MISSING for s in starts):
        return True
    if len(parts) == 1 and hasattr(builtins, parts[0]):
        return True
    if _resolve_absolute(name):
        return True
    return any(
        _getattr_path(importlib.import_module(m), parts) is not _MISSING for m in ftc_modules()
    )


def _role_target(text: str) -> str:
    """``~ftc.x.f``, ``title <ftc.x.f>``, ``f()`` -> the name referenced."""
    m = re.search(r"<([^>]+)>\s*$", text)
    target = m.group(1) if m else text
    target = target.strip().lstrip("~!")
    return target.removesuffix("()")


def test_every_ftc_module_has_docstrings_to_check() -> None:
    """The collector sees the package (guards against a test that checks nothing)."""
    docs = ftc_docs()
    assert len({d.module for d in docs}) >= 40
    assert sum(len(ROLE.findall(d.text)) for d in docs) >= 100


def test_references_in_docstrings_resolve() -> None:
    bad: list[str] = []
    for doc in ftc_docs():
        for m in ROLE.finditer(doc.text):
            role, text = m.groups()
            if not resolves(_role_target(text), doc):
                bad.append(f"{doc.where(m.start())}: :{role}:`{text}` ({doc.module})")
        for m in LITERAL.finditer(doc.text):
            if not _resolve_absolute(m.group(1)):
                bad.append(f"{doc.where(m.start())}: ``{m.group(1)}``")
    assert not bad, "docstrings name what does not exist:\n" + "\n".join(sorted(set(bad)))


def test_ftc_names_in_bench_and_tests_resolve() -> None:
    """The ``ftc.`` names that benchmarks and tests give in docstrings and comments exist."""
    dotted = re.compile(r"(?<![\w./])(ftc(?:\.[A-Za-z_]\w*)+)")
    bad: list[str] = []
    for root in (REPO / "bench", REPO / "tests"):
        for path in _py_files(root):
            if path == Path(__file__).resolve():  # its examples are placeholders
                continue
            text = _comments_and_docstrings(path)
            names = [m.group(1) for m in dotted.finditer(text)]
            names += [_role_target(m.group(2)) for m in ROLE.finditer(text)]
            bad += [
                f"{path.relative_to(REPO)}: {n}"
                for n in names
                if n.startswith("ftc.") and not _resolve_absolute(n)
            ]
    assert not bad, "names that do not exist:\n" + "\n".join(sorted(set(bad)))


def test_no_issue_numbers_in_docstrings() -> None:
    docs = list(ftc_docs())
    for root in (REPO / "bench", REPO / "tests"):
        for path in _py_files(root):
            docs.extend(_docs_of(path, _module_name(path)))
    bad = [f"{d.where(m.start())}: {m.group(0)!r}" for d in docs for m in ISSUE.finditer(d.text)]
    assert not bad, "docstrings refer to issue numbers (say the thing itself):\n" + "\n".join(bad)


def _comments_and_docstrings(path: Path) -> str:
    """The docstrings and comments of a Python file, one text."""
    src = path.read_text(encoding="utf-8")
    parts = [
        t.string
        for t in tokenize.generate_tokens(io.StringIO(src).readline)
        if t.type == tokenize.COMMENT
    ]
    parts += [d.text for d in _docs_of(path, "")]
    return "\n".join(parts)


def _texts_naming_paths() -> list[tuple[Path, str]]:
    texts = [(p, _comments_and_docstrings(p)) for p in _py_files(PKG)]
    for root in (REPO / "bench", REPO / "tests"):
        texts += [(p, _comments_and_docstrings(p)) for p in _py_files(root)]
    for md in [*sorted((REPO / "docs").glob("*.md")), *sorted(REPO.glob("*/README.md"))]:
        texts.append((md, md.read_text(encoding="utf-8")))
    texts.append((REPO / "README.md", (REPO / "README.md").read_text(encoding="utf-8")))
    return texts


def test_paths_named_in_docstrings_and_docs_exist() -> None:
    bad: list[str] = []
    for path, text in _texts_naming_paths():
        for m in PATH.finditer(text):
            named = m.group(1)
            if not (REPO / named).exists():
                line = text.count("\n", 0, m.start()) + 1
                where = f"{path.relative_to(REPO)}"
                if path.suffix == ".md":
                    where += f":{line}"
                bad.append(f"{where}: {named}")
    assert not bad, "paths that do not exist:\n" + "\n".join(sorted(set(bad)))


@pytest.mark.parametrize(
    "md",
    [*sorted((REPO / "docs").glob("*.md")), REPO / "README.md"],
    ids=lambda p: p.name,
)
def test_ftc_names_in_markdown_resolve(md: Path) -> None:
    text = md.read_text(encoding="utf-8")
    named = [(m.start(), m.group(1)) for m in MD_NAME.finditer(text)]
    for m in MD_IMPORT.finditer(text):  # "from ftc.x import a, b" in code blocks
        named += [(m.start(), f"{m.group(1)}.{a.strip()}") for a in m.group(2).split(",")]
    bad = [
        f"{md.relative_to(REPO)}:{text.count(chr(10), 0, at) + 1}: {name}"
        for at, name in named
        if not _resolve_absolute(name)
    ]
    assert not bad, "names that do not exist:\n" + "\n".join(bad)
