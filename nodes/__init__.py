"""Geometry and the paper's steps as node types.

- :mod:`animsynth.nodes.kernels`: pure numpy/scipy geometry, one job per
  function, importing nothing of the engine;
- :mod:`animsynth.nodes.formats`: reading and writing mesh, animation and
  picture files;
- :mod:`animsynth.nodes.steps`: the node types, thin typed declarations
  around kernels (importing ``animsynth.nodes.steps`` registers them; the
  package entry point ``animsynth.plugins`` names it);
- :mod:`animsynth.nodes.types`: the port types of the domain;
- :mod:`animsynth.nodes.recipes`: the paper's layer chain, built once for the
  studio, the bench, the tests and the README.

Importing a kernel imports nothing else: no node type is registered and no
solver library is loaded until a step or a kernel that needs it is imported.
"""
