"""The README tells the truth: its Python example runs and its catalog is complete."""

from __future__ import annotations

import re
from pathlib import Path

import animsynth.nodes.steps  # noqa: F401  (registers the node types)
from animsynth.graph import registry

README = (Path(__file__).resolve().parents[1] / "README.md").read_text()


def test_quick_start_is_two_commands_demo_then_tests():
    block = re.search(r"## Quick start\n\n```sh\n(.*?)```", README, re.S).group(1)
    commands = block.strip().splitlines()
    assert len(commands) == 2
    assert commands[0].endswith("animsynth demo") and "pip install" in commands[0]
    assert commands[1] == "python -m pytest"


def test_python_example_runs_and_recomputes_only_downstream_of_the_scribble(monkeypatch, tmp_path):
    monkeypatch.chdir(tmp_path)
    code = re.search(r"```python\n(.*?)```", README, re.S).group(1)
    scope: dict = {}
    exec(compile(code, "README.md", "exec"), scope)
    computed = {n for n, s in scope["result"].statuses.items() if s == "computed"}
    assert computed == {"wings_scribble", "wings_selection", "wings_weights", "wings", "result"}
    assert scope["animation"].frames.shape[0] == 48


def test_catalog_table_lists_every_node_type():
    table = README[README.index("## Node catalog"):README.index("## Formats")]
    listed = set(re.findall(r"^\| `(\w+)` \|", table, re.M))
    ours = {t for t in registry.type_ids()
            if registry.get(t).__module__.startswith("animsynth.nodes.")}
    assert listed == ours
