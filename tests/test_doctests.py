"""The Examples in the docstrings run, as in networkx: every module of the package is
imported under its installed name (animsynth.*) and its doctests are executed."""

from __future__ import annotations

import doctest
import importlib
import pkgutil

import pytest

import animsynth.apps
import animsynth.graph
import animsynth.nodes.steps  # noqa: F401  (registers the node types)
import animsynth.runtime

# The studio's server and the optional renderers start processes or need a browser.
SKIPPED_PREFIXES = ("animsynth.apps.studio.app",)


def modules() -> list[str]:
    names = []
    for package in (animsynth.graph, animsynth.nodes, animsynth.runtime, animsynth.apps):
        for info in pkgutil.walk_packages(package.__path__, package.__name__ + "."):
            if not info.name.startswith(SKIPPED_PREFIXES):
                names.append(info.name)
    return sorted(names)


def test_there_are_examples_to_run():
    examples = 0
    for name in modules():
        finder = doctest.DocTestFinder()
        examples += sum(len(t.examples) for t in finder.find(importlib.import_module(name)))
    assert examples >= 20


@pytest.mark.parametrize("name", modules())
def test_docstring_examples_run(name):
    module = importlib.import_module(name)
    result = doctest.testmod(module, optionflags=doctest.ELLIPSIS | doctest.NORMALIZE_WHITESPACE)
    assert result.failed == 0, f"{result.failed} of {result.attempted} examples failed in {name}"
