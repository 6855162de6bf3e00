"""Geometry and the paper's steps as node types.

- :mod:`animsynth.nodes.kernels`: pure numpy/scipy geometry, one job per
  function, importing nothing of the engine;
- :mod:`animsynth.nodes.formats`: reading and writing mesh, animation and
  picture files;
- :mod:`animsynth.nodes.steps`: the node types, thin typed declarations
  around kernels (importing this package registers them);
- :mod:`animsynth.nodes.types`: the port types of the domain;
- :mod:`animsynth.nodes.recipes`: the paper's layer chain, built once for the
  studio, the bench, the tests and the README.
"""

from animsynth.nodes import steps  # noqa: F401  (registers every node type)
