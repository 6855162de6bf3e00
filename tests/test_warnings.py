"""Node warnings reach the user: the progress display, ``--report``, ``plan`` and the
studio's run summary, also when the node that warned is found in the cache."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
from clitools import animsynth as run_cli

import animsynth.nodes.steps  # noqa: F401  (registers the node types)
from animsynth.apps.studio.model import describe_run
from animsynth.graph.fileformat import load_graph
from animsynth.runtime import Session

NOWHERE = [[0.0, 50.0, 0.0, 0.1]]  # far above the monster: marks no face


def legs_graph(folder: Path, spheres) -> Path:
    creature = {"triangles": 2000, "frames": 6}
    nodes = {
        "monster": {"type": "creature", "params": {"kind": "monster", "motion": "rest", **creature}},
        "legs_source": {"type": "creature", "params": {"kind": "quadruped", **creature}},
        "gradients": {"type": "gradients", "inputs": {"animation": "legs_source"}},
        "indicator": {"type": "indicator", "inputs": {"mesh": "legs_source.mesh",
                                                      "gradients": "gradients"}},
        "markers": {"type": "creature_markers", "inputs": {"source": "legs_source.landmarks",
                                                           "target": "monster.landmarks"}},
        "warp": {"type": "warp", "inputs": {"source": "legs_source.mesh", "target": "monster.mesh",
                                            "markers": "markers"}},
        "correspondence": {"type": "correspondence", "inputs": {"source": "warp.source",
                                                                "target": "warp.target"}},
        "partition": {"type": "partition", "inputs": {"flexibility": "indicator",
                                                      "correspondence": "correspondence",
                                                      "mesh": "monster.mesh"}},
        "scribble": {"type": "scribble", "inputs": {"mesh": "monster.mesh"},
                     "params": {"spheres": spheres}},
        "selection": {"type": "select", "inputs": {"partition": "partition",
                                                   "scribble": "scribble"}},
    }
    path = folder / "legs.json"
    path.write_text(json.dumps({"animsynth": 1, "nodes": nodes}))
    return path




def test_an_empty_selection_warns_in_the_output_the_report_and_the_plan(tmp_path):
    legs_graph(tmp_path, NOWHERE)
    for attempt in ("computed", "cached"):
        run = run_cli("run", "legs.json", "--cache", "c", "--report", "r.json", cwd=tmp_path)
        assert run.returncode == 0, run.stderr  # a warning never changes the exit code
        assert "warning: selection: the scribble marks no face" in run.stderr
        records = {r["id"]: r for r in json.loads((tmp_path / "r.json").read_text())["nodes"]}
        assert records["selection"]["status"] == attempt
        assert records["selection"]["warnings"] == [
            "the scribble marks no face, so nothing is selected: check its units and place"]
        assert all(r["warnings"] == [] for i, r in records.items() if i != "selection")
    plan = run_cli("plan", "legs.json", "--cache", "c", "--json", cwd=tmp_path)
    items = {n["id"]: n for n in json.loads(plan.stdout)["nodes"]}
    assert items["selection"]["verdict"] == "cached"
    assert "marks no face" in items["selection"]["warnings"][0]


@pytest.mark.parametrize("spheres, expected", [
    (NOWHERE, "marks no face"),
    ([[0.0, 0.0, 0.0, 100.0]], "the selection is every stiff part"),
])
def test_selection_warnings_reach_the_studio_summary(tmp_path, spheres, expected):
    result = Session(load_graph(legs_graph(tmp_path, spheres)), cache_dir=False).run()
    assert any(expected in w for w in result.states["selection"].warnings)
    assert expected in describe_run(result, 1.0)
