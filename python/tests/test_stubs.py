"""The type stubs (evovis/__init__.pyi) describe exactly what the native module has, so editors
complete what exists and nothing else; everything public has a docstring."""

import ast
import inspect
from pathlib import Path

import evovis

STUBS = Path(evovis.__file__).with_name("__init__.pyi")


def stubbed():
    tree = ast.parse(STUBS.read_text())
    top, classes = set(), {}
    for node in tree.body:
        if isinstance(node, (ast.FunctionDef, ast.ClassDef)):
            top.add(node.name)
        if isinstance(node, ast.ClassDef):
            classes[node.name] = {
                n.name for n in node.body if isinstance(n, ast.FunctionDef) and not n.name.startswith("_")
            }
        if isinstance(node, ast.AnnAssign) and isinstance(node.target, ast.Name):
            top.add(node.target.id)
    return top, classes


def test_the_stubs_name_every_public_thing_and_nothing_else():
    top, classes = stubbed()
    assert STUBS.is_file() and (STUBS.parent / "py.typed").is_file()
    assert top == set(evovis.__all__), top ^ set(evovis.__all__)
    for name, members in classes.items():
        cls = getattr(evovis, name)
        if issubclass(cls, BaseException):
            continue
        public = {m for m in dir(cls) if not m.startswith("_")}
        assert members == public, (name, members ^ public)


def test_every_function_and_class_says_what_it_does():
    for name in evovis.__all__:
        thing = getattr(evovis, name)
        if isinstance(thing, str):
            continue
        assert inspect.getdoc(thing), name
    for method in ["detect", "scores", "save", "to_rust", "graph_dot"]:
        assert inspect.getdoc(getattr(evovis.Detector, method)), method
