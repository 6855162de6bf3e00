"""``animsynth bench``: the paper's Table 1 measured on this machine, through the engine.

For each size (Dino ~20k, Monster ~40k, Elephant ~85k triangles, 48 frames) a
scenario graph transfers a galloping source onto a target with one scribbled
layer: source gradients, indicator, warp, correspondence, partition,
selection, blending weights, blend, transfer, and a pose edit solved for the
frame on screen. The Elephant uses ``elephant-gallop.npz`` from the shared
data when it is there (onto a stretched copy of itself, with marker pairs
spread over the mesh), procedural creatures otherwise.

Each size runs in its own process, so that its peak memory is its own. In it,
the graph runs cold several times in fresh sessions (the node timings are
medians over those runs), then, in one long-lived session as an interactive
tool holds it, the scribble is changed and the pose edited several times;
the ratio of a cold run to a scribble change is measured in that process.
A scribble change is progressive, as the studio shows it: the frame on
screen first (``first_frame_s``: the blending weights, that frame's blend
and one solve, :class:`~animsynth.nodes.recipes.FramePreview`), then the
whole animation (``scribble_change_s`` counts both).
Last, the studio's model takes over that session for brush strokes and pose
drags, the edits the studio makes.

The layer chain comes from the recipes (:mod:`animsynth.nodes.recipes`), as in
the studio and the tests, so the bench times the chain users run.
"""

from __future__ import annotations

import json
import os
import platform
import resource
import statistics
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

from animsynth.graph.model import Graph, OutputRef
from animsynth.nodes.recipes import add_layer, add_transfer, frame_preview
from animsynth.runtime.events import RunRecorder
from animsynth.runtime.session import Session

# Triangles and frames of each size; "million" is not in the paper: it shows
# what fits in memory (run it alone, with --repeats 1: a cold run takes minutes).
SIZES = {"dino": (20000, 48), "monster": (40000, 48), "elephant": (84638, 48),
         "million": (1_000_000, 10)}
# The memory cache of each size's session: the default, except where the values a
# scribble change needs (mapped gradients, correspondence) outgrow it.
MEMORY = {"dino": 1 << 30, "monster": 1 << 30, "elephant": 1 << 30, "million": 3 << 30}
# Wang & Lee, Table 1 (C++ on a Pentium 4 3.4 GHz): triangles, blending,
# factorization and solve per frame, in seconds.
PAPER = {"dino": (20000, 1.063, 1.688, 0.078), "monster": (39998, 2.312, 5.687, 0.156),
         "elephant": (85796, 6.922, 11.574, 0.391)}
DEFAULT_DATA = Path(__file__).resolve().parents[2] / "shared" / "data"
ELEPHANT = Path("gallop") / "elephant-gallop.npz"

# Legs to scribble, as spheres [x, y, z, radius] in the target's coordinates:
# front left, front right, hind left, hind right.
PROCEDURAL_LEGS = ([0.42, 0.4, 0.2, 0.4], [0.42, 0.4, -0.2, 0.4],
                   [-0.58, 0.45, 0.21, 0.4], [-0.58, 0.45, -0.21, 0.4])
ELEPHANT_LEGS = ([0.13, 0.2, 0.27, 0.25], [-0.13, 0.2, 0.27, 0.25],
                 [0.13, 0.2, -0.46, 0.25], [-0.13, 0.2, -0.46, 0.25])
# Scribbles in the order the bench makes them: each selects other legs than the
# ones before, so that no change can be answered from the cache.
SCREEN_FRAME = 24  # the frame on screen when a scribble changes: solved first
LAYER = "legs"  # the scribbled layer's name: its nodes are legs_warp, legs_scribble...
LEG_SETS = ((0, 1), (2, 3), (0, 2), (1, 3), (0, 3), (1, 2), (0, 1, 2), (1, 2, 3), (0, 1, 2, 3))


def scenario(size: str, data: Path) -> tuple[Graph, str, list]:
    """The graph of one size, where its source comes from, and its scribbles."""
    g = Graph(data if data.is_dir() else Path.cwd())
    if size == "elephant" and (data / ELEPHANT).is_file():
        source = g.add("source", "load_animation", path=str(data / ELEPHANT))
        target = g.add("target", "transform", mesh=source["mesh"], scale=[1.15, 0.9, 1.05])
        # Marker pairs on every 700th vertex: the target is a stretched copy of the source.
        markers = g.add("markers", "load_markers", pairs=[[i, i] for i in range(0, 42321, 700)])
        source_mesh, target_mesh, origin = source["mesh"], target, "data"
        legs = [[x * 1.15, y * 0.9, z * 1.05, r] for x, y, z, r in ELEPHANT_LEGS]
    else:
        triangles, frames = SIZES[size]
        source = g.add("source", "creature", kind="quadruped", motion="gallop",
                       triangles=triangles, frames=frames)
        target = g.add("target", "creature", kind="monster", motion="rest", triangles=triangles)
        markers = g.add("markers", "creature_markers", source=source["landmarks"],
                        target=target["landmarks"])
        source_mesh, target_mesh, origin = source["mesh"], target["mesh"], "procedural"
        legs = PROCEDURAL_LEGS
    scribbles = [[legs[i] for i in chosen] for chosen in LEG_SETS]
    layer_graph(g, source, source_mesh, target_mesh, markers, scribbles[0])
    return g, origin, scribbles


def layer_graph(g: Graph, source: OutputRef, source_mesh: OutputRef, target: OutputRef,
                markers: OutputRef, spheres: list) -> None:
    """One scribbled layer (``legs``) of ``source`` on ``target``, its transfer and a pose edit."""
    legs = add_layer(g, LAYER, "blend", source, source_mesh, target, markers,
                     scribble={"spheres": spheres})
    add_transfer(g, "transfer", target, legs.gradients)
    pose = g.add("pose", "pose", weights=legs["weights"], axis=[0.0, 0.0, 1.0], angle=10.0)
    g.add("posed_frame", "transfer", system="transfer_system", gradients=legs.gradients,
          rotations=pose, frames=[0])


def timed_run(session: Session, targets: list[str]) -> tuple[float, dict[str, float]]:
    """Wall seconds of one run and the seconds of each node that computed."""
    recorder = RunRecorder()
    start = time.perf_counter()
    result = session.run(targets=targets, callbacks=[recorder])
    seconds = time.perf_counter() - start
    if result.failures:
        raise RuntimeError("; ".join(str(f) for f in result.failures))
    return seconds, {e.node_id: e.seconds for e in recorder.finished.values()
                     if e.status == "computed"}


def measure(size: str, data: Path, repeats: int) -> dict:
    """Every figure of one size, in this process (see the module docstring)."""
    from animsynth.runtime.cli import load_plugins

    load_plugins()
    graph, origin, scribbles = scenario(size, data)
    animation = ["transfer"]
    colds, nodes = [], []
    for _ in range(repeats):
        session = Session(graph.copy(), cache_dir=False, memory_bytes=MEMORY[size])
        seconds, per_node = timed_run(session, animation)
        colds.append(seconds)
        nodes.append(per_node)
    changes, firsts, poses = [], [], []
    preview = frame_preview(session.graph, "transfer")
    for spheres in scribbles[1:1 + 2 * repeats]:
        # Progressive, as the studio shows a change: the frame on screen, then the rest.
        session.set(f"{LAYER}_scribble", "spheres", spheres)
        start = time.perf_counter()
        needs = session.run(preview.nodes())
        preview.solve(needs, SCREEN_FRAME)
        firsts.append(time.perf_counter() - start)
        changes.append(firsts[-1] + timed_run(session, animation)[0])
    timed_run(session, ["posed_frame"])  # the first pose edit also solves the weights' layer
    for i in range(2 * repeats):
        session.set("pose", "angle", 10.0 + 5.0 * (i + 1))
        poses.append(timed_run(session, ["posed_frame"])[0])
    result = session.run(targets=["transfer"])
    mesh, frames = result["transfer"].reference, result["transfer"].n_frames
    gif = gif_seconds_per_frame(result["transfer"], repeats) if size != "million" else None
    del session, result  # the studio's session below replaces it, as a new studio would
    # The million-triangle size shows what fits; a second cold run there takes minutes.
    strokes, drags = (studio_edits(graph, scribbles, MEMORY[size], repeats)
                      if size != "million" else ([], []))

    def node(name: str) -> float:
        return statistics.median(n.get(name, 0.0) for n in nodes)

    cold = statistics.median(colds)
    change = statistics.median(changes)
    return {
        "triangles": int(mesh.faces.shape[0]), "frames": frames, "source": origin,
        "warp_s": node(f"{LAYER}_warp"), "correspondence_s": node(f"{LAYER}_correspondence"),
        "blend_weights_s": node(f"{LAYER}_blend_system") + node(f"{LAYER}_weights"),
        "factorization_s": node("transfer_system"),
        "solve_per_frame_s": node("transfer") / frames,
        "interpolate_per_frame_s": node(LAYER) / frames,
        "cold_run_s": cold, "first_frame_s": statistics.median(firsts),
        "scribble_change_s": change,
        "pose_edit_s": statistics.median(poses), "cold_over_rescribble": cold / change,
        "studio_stroke_s": statistics.median(strokes) if strokes else None,
        "studio_pose_drag_s": statistics.median(drags) if drags else None,
        "gif_per_frame_s": gif,
        "peak_rss_mb": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024,
        "runs": {"cold_s": colds, "first_frame_s": firsts, "scribble_change_s": changes,
                 "pose_edit_s": poses,
                 "studio_stroke_s": strokes, "studio_pose_drag_s": drags},
    }


# The studio's strokes, from the scenario's first scribble (legs 0 and 1): which
# leg each paints (+) or erases (-). Every stroke makes a selection that session
# has not seen, so none can be answered from its cache.
STROKES = ((2, False), (3, False), (0, True), (1, True), (0, False), (2, True))


def studio_edits(graph: Graph, scribbles: list, memory: int,
                 repeats: int) -> tuple[list, list]:
    """Seconds of brush strokes and pose drags in the studio's model, in a new session.

    A stroke paints (or erases) the faces of one leg (a sphere of the
    scenario's scribbles) and lasts until the new animation is there to
    play; a drag turns the part under a leg's face to a new angle and lasts
    until the shown frame is re-solved. What the browser then draws is not
    counted.
    """
    from animsynth.apps.studio import StudioModel
    from animsynth.nodes.kernels.picking import brush_faces

    model = StudioModel(Session(graph.copy(), cache_dir=False, memory_bytes=memory))
    model.run()
    mesh = model.target_mesh()
    legs = scribbles[-1]  # the scribble of all four legs

    def leg_faces(leg: int) -> np.ndarray:
        x, y, z, radius = legs[leg]
        return brush_faces(mesh.vertices, mesh.faces, (x, y, z), radius)

    strokes = [model.paint_faces(f"{LAYER}_scribble", leg_faces(leg), erase=erase).seconds
               for leg, erase in STROKES[:2 * repeats]]
    parts = model.value(f"{LAYER}_partition").parts
    leg = leg_faces(0)
    face = int(leg[np.argmax(parts[leg] >= 0)])
    model.preview_pose(f"{LAYER}_scribble", face, 5.0)  # the drag's first step selects the part
    drags = []
    for i in range(2 * repeats):
        start = time.perf_counter()
        model.preview_pose(f"{LAYER}_scribble", face, 10.0 + 5.0 * i)
        drags.append(time.perf_counter() - start)
    return strokes, drags


def machine() -> dict:
    """What the figures were measured on."""
    import numpy
    import scipy

    cpu = platform.processor()
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                cpu = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    return {"cpu": cpu, "cores": os.cpu_count(), "python": platform.python_version(),
            "numpy": numpy.__version__, "scipy": scipy.__version__,
            "system": f"{platform.system()} {platform.release()}"}


def gif_seconds_per_frame(animation, repeats: int) -> float:
    """Seconds per frame to draw an animation as a 480x360 GIF (the demo's movie),
    rendering and encoding, median of ``repeats`` whole movies."""
    import tempfile

    from animsynth.nodes.formats.images import write_movie
    from animsynth.nodes.kernels.pictures import View, animation_pictures

    seconds = []
    with tempfile.TemporaryDirectory() as folder:
        for _ in range(repeats):
            start = time.perf_counter()
            rendered = animation_pictures(animation, View(480, 360, 30.0))
            write_movie(Path(folder) / "bench.gif", rendered.images, animation.fps,
                        rendered.renderer)
            seconds.append((time.perf_counter() - start) / animation.n_frames)
    return statistics.median(seconds)


def table(results: dict) -> str:
    """The results beside the paper's Table 1, as text."""
    lines = [f"{'':9} {'tris':>7} {'fr':>3} {'src':>5} | {'blending s':>17} | {'factorize s':>17} | "
             f"{'solve ms/frame':>17} | {'warp':>5} {'corr':>5} {'interp':>6} | "
             f"{'cold':>6} {'first':>5} {'scribble':>8} {'ratio':>5} {'pose ms':>7} {'peak MB':>7} | "
             f"{'stroke':>6} {'drag':>5} {'gif':>5}",
             f"{'':9} {'':>7} {'':>3} {'':>5} | {'ours':>8} {'paper':>8} | {'ours':>8} {'paper':>8} | "
             f"{'ours':>8} {'paper':>8} | {'s':>5} {'s':>5} {'ms/fr':>6} | {'s':>6} {'ms':>5} {'s':>8} "
             f"{'':>5} {'':>7} {'':>7} | {'s':>6} {'ms':>5} {'ms/fr':>5}"]
    for size, r in results.items():
        _, blending, factorization, solve = PAPER.get(size, (0, np.nan, np.nan, np.nan))
        lines.append(
            f"{size:9} {r['triangles']:>7} {r['frames']:>3} {r['source'][:5]:>5} | "
            f"{r['blend_weights_s']:8.3f} "
            f"{blending:8.3f} | {r['factorization_s']:8.3f} {factorization:8.3f} | "
            f"{1000 * r['solve_per_frame_s']:8.1f} {1000 * solve:8.1f} | {r['warp_s']:5.2f} "
            f"{r['correspondence_s']:5.2f} {1000 * r['interpolate_per_frame_s']:6.1f} | "
            f"{r['cold_run_s']:6.2f} {1000 * r['first_frame_s']:5.1f} "
            f"{r['scribble_change_s']:8.3f} {r['cold_over_rescribble']:5.1f} "
            f"{1000 * r['pose_edit_s']:7.1f} {r['peak_rss_mb']:7.0f} | "
            + (f"{r['studio_stroke_s']:6.3f} {1000 * r['studio_pose_drag_s']:5.1f}"
               if r["studio_stroke_s"] is not None else f"{'-':>6} {'-':>5}")
            + (f" {1000 * r['gif_per_frame_s']:5.1f}" if r.get("gif_per_frame_s") else f" {'-':>5}"))
    lines.append("Paper: C++ on a Pentium 4 3.4 GHz (Table 1). Ours: medians; "
                 "one process per size; stroke and drag: the studio's model, no browser; "
                 "gif: a 480x360 GIF of the result, drawing and encoding.")
    return "\n".join(lines)


def profile_change(size: str, data: Path, top: int = 20) -> str:
    """Where a scribble change's time goes: one change, after a cold run, under cProfile,
    as the ``top`` functions by their own time and by time including calls."""
    import cProfile
    import io
    import pstats

    from animsynth.runtime.cli import load_plugins

    load_plugins()
    graph, _, scribbles = scenario(size, data)
    session = Session(graph, cache_dir=False, memory_bytes=MEMORY[size])
    timed_run(session, ["transfer"])
    session.set(f"{LAYER}_scribble", "spheres", scribbles[1])
    profiler = cProfile.Profile()
    profiler.enable()
    seconds, per_node = timed_run(session, ["transfer"])
    profiler.disable()
    out = io.StringIO()
    out.write(f"{size}: a scribble change took {seconds:.3f} s; nodes computed: "
              + ", ".join(f"{n} {s:.3f} s" for n, s in per_node.items()) + "\n")
    for order in ("tottime", "cumulative"):
        stats = pstats.Stats(profiler, stream=out)
        stats.strip_dirs().sort_stats(order).print_stats(top)
    return out.getvalue()


def run_bench(sizes: list[str], data: Path, repeats: int, json_path: str | None,
              profile: bool = False) -> int:
    """Measure each size in a child process, print the table, write the JSON; with
    ``profile``, print where a scribble change's time goes instead."""
    if profile:
        for size in sizes:
            print(profile_change(size, data))
        return 0
    results = {}
    for size in sizes:
        print(f"measuring {size} ...", file=sys.stderr, flush=True)
        child = subprocess.run([sys.executable, "-m", "animsynth.apps.bench", size, str(data),
                                str(repeats)], capture_output=True, text=True)
        if child.returncode != 0:
            print(child.stderr, file=sys.stderr)
            return 1
        results[size] = json.loads(child.stdout.strip().splitlines()[-1])
    report = {"machine": machine(), "sizes": results}
    print(table(results))
    if json_path:
        Path(json_path).write_text(json.dumps(report, indent=2) + "\n")
    return 0


if __name__ == "__main__":
    size_arg, data_arg, repeats_arg = sys.argv[1:4]
    print(json.dumps(measure(size_arg, Path(data_arg), int(repeats_arg))))
