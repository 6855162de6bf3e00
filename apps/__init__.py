"""Applications on top of the engine and the nodes: the studio and the bench.

They import kernels (:mod:`animsynth.nodes.kernels`), the recipes
(:mod:`animsynth.nodes.recipes`) and the engine's public API; nothing under
``graph/``, ``runtime/`` or ``nodes/`` imports them, except the command line,
which loads one when its subcommand runs.
"""
