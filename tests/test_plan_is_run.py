"""plan is a dry run of run: for single edits, in a new process on a shared disk cache,
every node ``plan --json`` calls cached is cached in the run, every node it calls
recompute is computed with the same reason; only nodes it marks ``depends`` may go
either way (early cutoff). Both ask the same resolver (runtime/resolver.py)."""

from __future__ import annotations

import json
import math
from pathlib import Path

import pytest
from test_cli import animsynth

NODES = {
    "a": {"type": "toy_const", "params": {"value": [1, 2]}},
    "b": {"type": "toy_const", "params": {"value": [3, 4]}},
    "s": {"type": "toy_add", "inputs": {"a": "a", "b": "b"}},
    "f": {"type": "toy_factor", "inputs": {"x": "s"}},
    "ap": {"type": "toy_apply", "inputs": {"solver": "f", "x": "b"}},
    "pk": {"type": "toy_pack", "inputs": {"x": "ap"}},
    "bytes_back": {"type": "toy_unpack", "inputs": {"packed": "pk.packed"}},
    "handle_back": {"type": "toy_unpack", "inputs": {"packed": "pk.handle"}, "cache": "always"},
    "y": {"type": "toy_scale", "inputs": {"x": "bytes_back"}, "params": {"factor": 2}},
    "z": {"type": "toy_scale", "inputs": {"x": "handle_back"}, "params": {"factor": 3}},
    "l": {"type": "toy_load", "params": {"path": "n.txt"}},
    "t": {"type": "toy_add", "inputs": {"a": "l", "b": "y"}},
    "save": {"type": "toy_save", "inputs": {"x": "t"}, "params": {"path": "out/t.txt"}},
}
EDITS = [("a", "value=[5,6]"), ("b", "value=[3,4]"), ("y", "factor=7"), ("z", "factor=1"),
         ("save", "path=out/u.txt"), ("file", "n.txt")]


def verdicts(tmp_path: Path, *sets: str, may_fail: bool = False) -> tuple[dict, dict]:
    args = [a for s in sets for a in ("--set", s)]
    planned = animsynth("plan", "g.json", "--cache", "cache", "--json", *args, cwd=tmp_path)
    assert planned.returncode == 0, planned.stderr
    plan = {n["id"]: n for n in json.loads(planned.stdout)["nodes"]}
    ran = animsynth("run", "g.json", "--cache", "cache", "--report", "r.json", "-q", *args,
                    cwd=tmp_path)
    assert ran.returncode == 0 or (may_fail and ran.returncode == 2), ran.stderr
    run = {n["id"]: n for n in json.loads((tmp_path / "r.json").read_text())["nodes"]}
    return plan, run


@pytest.mark.parametrize("edit", EDITS, ids=[e[0] for e in EDITS])
def test_plan_says_what_the_run_does(tmp_path, edit):
    (tmp_path / "out").mkdir()
    (tmp_path / "n.txt").write_text("1 1")
    (tmp_path / "g.json").write_text(json.dumps({"animsynth": 1, "nodes": NODES}))
    verdicts(tmp_path)  # fill the cache
    node, change = edit
    sets = () if node == "file" else (f"{node}.{change}",)
    if node == "file":
        (tmp_path / change).write_text("2 2")
    plan, run = verdicts(tmp_path, *sets)
    assert set(plan) == set(run)
    for node_id, item in plan.items():
        status = run[node_id]["status"]
        if item["verdict"] == "cached":
            assert status == "cached", (node_id, item, run[node_id])
        elif item["verdict"] == "recompute":
            assert status == "computed", (node_id, item, run[node_id])
            assert run[node_id]["reason"] == item["reason"], node_id
    # 'handle_back' recomputes every run and reads pk's handle, which the disk cannot
    # keep: in a new process pk is made again, and plan says so, with the run's reason.
    # (Its bytes output is stored, so 'bytes_back' alone would not need it.)
    if plan["pk"]["verdict"] != "depends":
        assert plan["pk"]["verdict"] == "recompute"
        assert "'handle_back' reads them" in plan["pk"]["reason"]


def single_edits(graph: dict, seed: int = 12) -> list[str]:
    """One random edit of a parameter of each node type of ``graph`` that has any:
    ``NODE.PARAM=VALUE`` with a new value near the current one, inside its range."""
    import random

    import animsynth.nodes.steps  # noqa: F401  (the catalog says what the parameters are)
    from animsynth.graph import registry

    rng = random.Random(seed)
    first_of_type = {}
    for node_id, node in graph["nodes"].items():
        first_of_type.setdefault(node["type"], node_id)
    edits = []
    for type_id, node_id in first_of_type.items():
        params = graph["nodes"][node_id].get("params", {})
        choices = []
        for name, param in registry.get(type_id).params.items():
            current = params.get(name, param.default)
            if param.kind == "output_path" and current:
                path = Path(current)
                choices.append(f"{name}={json.dumps(str(path.with_name('edited-' + path.name)))}")
            elif param.kind == "bool":
                choices.append(f"{name}={json.dumps(not current)}")
            elif param.kind in ("int", "float") and isinstance(current, (int, float)):
                low, high = param.range or (-math.inf, math.inf)
                step = 1 if param.kind == "int" else max(abs(current) * 0.1, 0.05)
                value = current + step if current + step <= high else current - step
                if low <= value <= high:
                    choices.append(f"{name}={json.dumps(value)}")
            elif param.choices and type_id != "creature":  # another creature breaks its markers
                others = [c for c in param.choices if c != current]
                choices.append(f"{name}={json.dumps(rng.choice(others))}")
        if choices:
            edits.append(f"{node_id}.{rng.choice(choices)}")
    return edits


@pytest.mark.slow
def test_plan_says_what_the_run_does_on_the_monster(tmp_path):
    """The same on graphs/monster.json: a random edit of a parameter of each node type."""
    graph = json.loads((Path(__file__).parents[1] / "graphs" / "monster.json").read_text())
    for node in graph["nodes"].values():  # outputs into the test's folder
        if "path" in node.get("params", {}):
            node["params"]["path"] = "out/" + Path(node["params"]["path"]).name
    (tmp_path / "g.json").write_text(json.dumps(graph))
    verdicts(tmp_path)  # fill the cache
    edits = single_edits(graph)
    assert len(edits) >= 15, edits
    for edit in edits:
        # Some edits make a node fail (root motion without a source): planned as a recompute.
        plan, run = verdicts(tmp_path, edit, may_fail=True)
        assert set(plan) == set(run), edit
        for node_id, item in plan.items():
            status = run[node_id]["status"]
            if status in ("failed", "blocked"):
                assert item["verdict"] != "cached", (edit, node_id, item, run[node_id])
            elif item["verdict"] == "cached":
                assert status == "cached", (edit, node_id, item, run[node_id])
            elif item["verdict"] == "recompute":
                assert status == "computed", (edit, node_id, item, run[node_id])
                assert run[node_id]["reason"] == item["reason"], (edit, node_id)
        assert any(i["verdict"] == "recompute" for i in plan.values()), edit
