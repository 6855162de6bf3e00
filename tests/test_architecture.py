"""The layers of the code and what each may import (README, Architecture).

Every module's imports are read from its source, those inside functions
included, so a lazy import cannot slip past; then importing the engine is
checked to load no geometry at all.
"""

from __future__ import annotations

import ast
import subprocess
import sys
from collections import defaultdict
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
FOLDERS = {"graph": "animsynth.graph", "runtime": "animsynth.runtime", "nodes": "animsynth.nodes",
           "apps": "animsynth.apps"}

# Layer -> the animsynth modules (prefixes) it may import. A layer is the most
# specific entry that names a module.
ALLOWED = {
    "animsynth.graph": ("animsynth.graph",),
    "animsynth.runtime": ("animsynth.graph", "animsynth.runtime"),
    "animsynth.nodes.kernels": ("animsynth.nodes.kernels",),
    # File writers share the engine's atomic-write primitives (standard library only).
    "animsynth.nodes.formats": ("animsynth.nodes.formats", "animsynth.nodes.kernels",
                                "animsynth.graph.scratch"),
    "animsynth.nodes.types": ("animsynth.graph.types",),
    "animsynth.nodes.steps": ("animsynth.graph", "animsynth.nodes.kernels", "animsynth.nodes.formats",
                              "animsynth.nodes.types", "animsynth.nodes.steps"),
    "animsynth.nodes.recipes": ("animsynth.graph", "animsynth.nodes.kernels", "animsynth.nodes.steps"),
    "animsynth.nodes": (),
    "animsynth.apps": ("animsynth.graph", "animsynth.runtime", "animsynth.nodes.kernels",
                       "animsynth.nodes.formats", "animsynth.nodes.recipes", "animsynth.nodes.types",
                       "animsynth.apps"),
}
# The command line starts the applications for their subcommands.
EXCEPTIONS = {"animsynth.runtime.cli": ("animsynth.apps.bench", "animsynth.apps.distributed_bench",
                                         "animsynth.apps.studio")}


def module_name(path: Path) -> str:
    parts = path.relative_to(ROOT).with_suffix("").parts
    name = ".".join((FOLDERS[parts[0]],) + parts[1:])
    return name.removesuffix(".__init__")


def imported(path: Path) -> set[str]:
    """Every animsynth module a file imports, at the top or inside a function."""
    names = set()
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.Import):
            names |= {alias.name for alias in node.names}
        elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            # `from animsynth.nodes import types` imports the submodule.
            names |= {node.module} | {f"{node.module}.{alias.name}" for alias in node.names
                                      if node.module in FOLDERS.values()}
    return {name for name in names if name.startswith("animsynth.")}


def layer_of(module: str) -> str:
    return max((layer for layer in ALLOWED if module == layer or module.startswith(layer + ".")),
               key=len)


def sources() -> list[Path]:
    return sorted(path for folder in FOLDERS for path in (ROOT / folder).rglob("*.py"))


def test_every_module_imports_only_what_its_layer_may():
    broken = []
    for path in sources():
        module = module_name(path)
        allowed = ALLOWED[layer_of(module)] + EXCEPTIONS.get(module, ())
        for name in sorted(imported(path)):
            if name == "animsynth.nodes" and layer_of(module) != "animsynth.nodes":
                continue  # the package itself: its __init__ imports nothing
            if not any(name == prefix or name.startswith(prefix + ".") for prefix in allowed):
                broken.append(f"{path.relative_to(ROOT)} imports {name}")
    assert not broken, "\n".join(broken)


def test_the_rules_see_real_imports():
    """The reader finds what the modules do import (a reader that found nothing would pass)."""
    found = {module_name(p): imported(p) for p in sources()}
    assert "animsynth.nodes.kernels.mesh" in found["animsynth.nodes.kernels.warp"]
    assert "animsynth.apps.studio" in found["animsynth.runtime.cli"]  # inside a function
    assert "animsynth.nodes.types" in found["animsynth.nodes.steps.warp"]


GEOMETRY = ("animsynth.nodes", "animsynth.apps", "scipy", "open3d", "cholespy", "potpourri3d",
            "skimage", "PIL", "viser")


def loaded_by(statement: str) -> list[str]:
    """The modules of GEOMETRY that a fresh interpreter has loaded after ``statement``."""
    code = (f"{statement}\nimport sys\n"
            f"print('\\n'.join(m for m in sys.modules if m.split('.')[0] in {GEOMETRY!r} "
            f"or m.startswith({GEOMETRY[:2]!r})))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    return out.stdout.split()


def test_the_engine_loads_no_geometry():
    engine = [module_name(p) for p in sources() if module_name(p).startswith(
        ("animsynth.graph", "animsynth.runtime"))]
    assert loaded_by("\n".join(f"import {m}" for m in engine)) == []


def test_a_kernel_loads_only_what_it_needs():
    """Importing a mesh kernel registers no node type and loads no solver library."""
    loaded = loaded_by("import animsynth.nodes.kernels.mesh")
    assert not [m for m in loaded if m.startswith(("animsynth.nodes.steps", "cholespy", "open3d",
                                                   "animsynth.apps"))]


def kernel_functions() -> dict[str, list[str]]:
    """Public top-level function names -> the modules of nodes/kernels and apps defining them."""
    defined = defaultdict(list)
    folders = [ROOT / "nodes" / "kernels", ROOT / "nodes" / "formats", ROOT / "apps"]
    for path in sorted(p for folder in folders for p in folder.rglob("*.py")):
        for node in ast.parse(path.read_text()).body:
            if isinstance(node, ast.FunctionDef) and not node.name.startswith("_"):
                defined[node.name].append(str(path.relative_to(ROOT)))
    return defined


def test_no_geometry_function_is_defined_twice():
    twice = {name: where for name, where in kernel_functions().items() if len(where) > 1}
    assert not twice, twice


@pytest.mark.parametrize("name", ["face_centroids", "matrices_from_quaternions", "brush_faces"])
def test_the_studio_uses_the_kernels(name):
    assert [where for where in kernel_functions()[name] if where.startswith("nodes/kernels/")]
