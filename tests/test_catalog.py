"""The node catalog documents every node type: ports, parameters and what the node does."""

from __future__ import annotations

import animsynth.nodes.steps  # noqa: F401  (registers the node types)
from animsynth.graph import registry
from animsynth.runtime.cli import describe_node_type, main


def test_every_node_type_has_a_summary_and_documented_parameters():
    for type_id in registry.type_ids():
        node_type = registry.get(type_id)
        assert node_type.summary(), f"{type_id} has no docstring"
        for name, param in node_type.params.items():
            assert param.doc, f"{type_id}.{name} has no doc"
        text = describe_node_type(node_type)
        for port in [*node_type.inputs, *node_type.outputs, *node_type.params]:
            assert f"  {port} " in text, f"{type_id}: {port} missing from its catalog entry"


def test_catalog_command_lists_the_papers_steps(capsys):
    assert main(["nodes"]) == 0
    listing = capsys.readouterr().out
    for step in ("gradients", "indicator", "warp", "correspondence", "partition", "scribble",
                 "select", "blend", "compound", "transfer", "pose", "load_mesh", "save_animation"):
        assert f"\n{step} " in "\n" + listing
    assert main(["nodes", "warp"]) == 0
    entry = capsys.readouterr().out
    assert "weight           float, default 10000.0" in entry and "markers          Markers" in entry
