"""The layers: core imports no study, pyarrow, dask or tqdm; study imports no ros, cli or paper."""

import ast
import os

PKG = os.path.join(os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__)))), "blfanbg_ros")


def imports(layer):
    for folder, _, files in os.walk(os.path.join(PKG, layer)):
        for f in files:
            if f.endswith(".py"):
                tree = ast.parse(open(os.path.join(folder, f), encoding="utf-8").read())
                for node in ast.walk(tree):
                    if isinstance(node, ast.Import):
                        yield from ((f, a.name) for a in node.names)
                    elif isinstance(node, ast.ImportFrom) and node.module:
                        yield f, node.module


def test_core_does_not_import_the_study_or_its_dependencies():
    banned = ("blfanbg_ros.study", "pyarrow", "dask", "distributed", "tqdm")
    assert not [(f, m) for f, m in imports("core") if m.startswith(banned)]


def test_study_imports_nothing_above_it():
    banned = ("blfanbg_ros.ros", "blfanbg_ros.cli", "blfanbg_ros.paper", "rclpy")
    found = list(imports("study"))
    assert any(m.startswith("blfanbg_ros.core") for _, m in found)  # the walk sees the imports
    assert not [(f, m) for f, m in found if m.startswith(banned)]
