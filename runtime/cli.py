"""The ``animsynth`` command: run, sweep, plan, validate, nodes, demo, bench, studio, cache.

Exit codes: 0 success; 2 an invalid graph or bad input, one message per
problem and no traceback; 1 an internal error (a bug), with its traceback.
Node types are found through the ``animsynth.plugins`` entry points (the
package's own ``animsynth.nodes``) and the modules named in
``$ANIMSYNTH_PLUGINS`` (comma-separated), so the engine itself never
imports geometry.
"""

from __future__ import annotations

import argparse
import contextlib
import importlib
import json
import os
import re
import signal
import sys
import threading
import time
import traceback
import warnings
from collections.abc import Sequence
from importlib.metadata import entry_points
from pathlib import Path
from typing import Any

from animsynth.graph import registry
from animsynth.graph.errors import GraphError
from animsynth.graph.fileformat import load_graph
from animsynth.graph.footprint import Written, resolved
from animsynth.graph.validate import overwrite_problems
from animsynth.runtime.events import ProgressPrinter
from animsynth.runtime.session import Session

EXIT_OK, EXIT_INTERNAL, EXIT_BAD_INPUT = 0, 1, 2


class UsageError(Exception):
    """A command line that cannot be carried out; exit code 2."""


def plugin_modules() -> tuple[str, ...]:
    """The modules that register node types: the ``animsynth.plugins`` entry points and
    ``$ANIMSYNTH_PLUGINS`` (comma-separated)."""
    modules = [ep.value for ep in entry_points(group="animsynth.plugins")]
    modules += [m.strip() for m in os.environ.get("ANIMSYNTH_PLUGINS", "").split(",") if m.strip()]
    return tuple(modules or ["animsynth.nodes.steps"])


def load_plugins() -> None:
    """Import every module that registers node types."""
    for module in plugin_modules():
        importlib.import_module(module)


def parse_set(text: str) -> tuple[str, str, Any]:
    """``NODE.PARAM=VALUE`` with VALUE as JSON, or as a plain string when it is not JSON."""
    target, sep, raw = text.partition("=")
    node, dot, param = target.partition(".")
    if not sep or not dot or not node or not param:
        raise UsageError(f"--set {text!r}: expected NODE.PARAM=VALUE, e.g. --set warp.weight=100")
    try:
        value = json.loads(raw)
    except json.JSONDecodeError:
        value = raw
    return node, param, value


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="animsynth", description=(
        "Assemble new mesh animations from existing ones (Wang & Lee, "
        "'Example-driven Animation Synthesis') with a cached node-graph engine."))
    parser.add_argument("--version", action="version", version=f"animsynth {package_version()}")
    commands = parser.add_subparsers(dest="command", required=True)

    def graph_command(name: str, help_text: str) -> argparse.ArgumentParser:
        sub = commands.add_parser(name, help=help_text)
        sub.add_argument("graph", help="graph file (JSON)")
        return sub

    def cache_options(sub: argparse.ArgumentParser,
                      default: str = "$ANIMSYNTH_CACHE or the per-user cache folder") -> None:
        sub.add_argument("--set", action="append", default=[], metavar="NODE.PARAM=JSON",
                         help="override a parameter (JSON, else a plain string); repeatable")
        group = sub.add_mutually_exclusive_group()
        group.add_argument("--cache", metavar="DIR", help=f"disk cache folder (default: {default})")
        group.add_argument("--no-cache", action="store_true", help="no disk cache")

    def dask_options(sub: argparse.ArgumentParser) -> None:
        sub.add_argument("--dask", nargs="?", const=LOCAL_CLUSTER, metavar="ADDRESS",
                         help="compute on Dask: a new local cluster, or the scheduler at "
                              "ADDRESS (e.g. tcp://127.0.0.1:8786); needs a disk cache that "
                              "every worker sees")
        sub.add_argument("--workers", type=int, metavar="N",
                         help="worker processes of a local cluster (default: one per core)")

    run = graph_command("run", "run a graph")
    cache_options(run)
    run.add_argument("--report", metavar="FILE", help="write a JSON record per node")
    run.add_argument("-q", "--quiet", action="store_true", help="print errors only")
    dask_options(run)
    sweep = graph_command("sweep", "run variants of a graph (a sweep file of parameter "
                          "values); what variants share is computed once")
    sweep.add_argument("sweep", help='sweep file: {"variants": {NAME: {"node.param": value}}, '
                       '"grid": {"node.param": [values]}}')
    sweep_cache = sweep.add_mutually_exclusive_group()
    sweep_cache.add_argument("--cache", metavar="DIR", help="disk cache folder")
    sweep_cache.add_argument("--no-cache", action="store_true", help="no disk cache")
    sweep.add_argument("--report", metavar="FILE", help="write a JSON record per variant and node")
    sweep.add_argument("-q", "--quiet", action="store_true", help="print the summary only")
    dask_options(sweep)
    plan = graph_command("plan", "tell what a run would recompute and why; runs nothing")
    cache_options(plan)
    plan.add_argument("--json", action="store_true",
                      help='print {"nodes": [{"id", "type", "verdict", "reason", "warnings"}]}')
    validate = graph_command("validate", "report every problem of a graph file")
    validate.add_argument("--set", action="append", default=[], metavar="NODE.PARAM=JSON",
                          help="check with this parameter overridden, as run would")
    demo = commands.add_parser("demo", help="run the embedded default, graphs/monster.json: "
                               "a procedural monster with wings, legs and arms from three sources")
    demo.add_argument("--out", default="animsynth-demo", metavar="DIR",
                      help="folder for the animation files and pictures (default: %(default)s)")
    demo.add_argument("--no-cache", action="store_true", help="no disk cache")
    bench = commands.add_parser("bench", help="time the pipeline at the sizes of the paper's "
                                "Table 1 and print ours beside the paper's")
    bench.add_argument("--sizes", nargs="+", default=["dino", "monster", "elephant"],
                       choices=["dino", "monster", "elephant", "million"],
                       help="which sizes (default: the paper's three; 'million' is a "
                       "1M-triangle, 10-frame memory check that takes minutes)")
    bench.add_argument("--json", metavar="FILE", help="also write the results as JSON")
    bench.add_argument("--repeats", type=int, default=3, help="cold runs per size (default 3); "
                       "scribble changes and pose edits are repeated twice as often")
    bench.add_argument("--profile", action="store_true", help="print where a scribble change's "
                       "time goes (cProfile, top functions) instead of the table")
    bench.add_argument("--data", metavar="DIR", help="the shared data folder "
                       "(default: ../shared/data beside the checkout)")
    bench.add_argument("--distributed", action="store_true", help="instead: two sweeps of 8 "
                       "variants (horse->camel warp weights, monster seeds) and "
                       "graphs/monster.json, serial against Dask (--workers)")
    bench.add_argument("--workers", type=int, default=2, metavar="N",
                       help="Dask workers for --distributed (default %(default)s)")
    studio = graph_command("studio", "a local web app to scribble layers with a brush and "
                           "watch the result replay; edits recompute only what is downstream")
    cache_options(studio, f"{STUDIO_CACHE} in the graph's folder")
    studio.add_argument("--host", default="127.0.0.1",
                        help="address to listen on (default: %(default)s, this machine only)")
    studio.add_argument("--port", type=int, default=8080,
                        help="port (default %(default)s; the next free one when taken)")
    cache = commands.add_parser("cache", help="the disk cache: where it is, how big, or clear it")
    cache.add_argument("action", choices=["info", "clear"], help="info: folder, entries, size; "
                       "clear: remove every entry and run record")
    cache.add_argument("--cache", metavar="DIR",
                       help="the cache folder (default: $ANIMSYNTH_CACHE or the per-user folder)")
    nodes = commands.add_parser("nodes", help="the node catalog")
    nodes.add_argument("type", nargs="?", help="one node type, in full")
    return parser


class Terminated(KeyboardInterrupt):
    """SIGTERM, raised like Ctrl-C so that every temp file is cleaned up on the way out."""


def _terminate(signum, frame) -> None:
    raise Terminated()


def _print_warning(message, category, filename, lineno, file=None, line=None) -> None:
    # A user reads the message, not the source line that raised it.
    print(f"animsynth: warning: {message}", file=sys.stderr)


def main(argv: Sequence[str] | None = None) -> int:
    for stream in (sys.stdout, sys.stderr):
        # A graph may hold text that is not valid Unicode (a lone surrogate); print it
        # escaped rather than fail on it.
        if hasattr(stream, "reconfigure"):
            stream.reconfigure(errors="backslashreplace")
    args = build_parser().parse_args(argv)
    warnings.showwarning = _print_warning
    if threading.current_thread() is threading.main_thread():
        signal.signal(signal.SIGTERM, _terminate)
    try:
        load_plugins()
        return COMMANDS[args.command](args)
    except GraphError as error:
        print_problems(error)
        return EXIT_BAD_INPUT
    except UsageError as error:
        print(f"animsynth: {error}", file=sys.stderr)
        return EXIT_BAD_INPUT
    except KeyboardInterrupt as interrupt:
        # Cache entries and outputs are renamed into place whole, so whatever was
        # finished is kept and the next run resumes from it.
        print("animsynth: interrupted; finished nodes are cached", file=sys.stderr)
        return 143 if isinstance(interrupt, Terminated) else 130


def print_problems(error: GraphError) -> None:
    prefix = f"{error.source}: " if error.source else ""
    for problem in error.problems:
        print(f"{prefix}{problem}", file=sys.stderr)
    count = len(error.problems)
    print(f"{count} problem{'s' if count != 1 else ''}; nothing was run", file=sys.stderr)


def open_session(args, backend=None) -> Session:
    overrides = [parse_set(text) for text in getattr(args, "set", [])]
    graph = load_graph(args.graph, overrides)
    cache_dir = False if args.no_cache else args.cache
    return Session(graph, cache_dir=cache_dir, name=str(Path(args.graph).resolve()),
                   backend=backend)


LOCAL_CLUSTER = "local"


@contextlib.contextmanager
def dask_backend(args):
    """The Dask backend ``--dask`` asks for (None without it), its client closed after."""
    if getattr(args, "dask", None) is None:
        if getattr(args, "workers", None) is not None:
            raise UsageError("--workers is for --dask")
        yield None
        return
    if args.no_cache:
        raise UsageError("--dask needs the disk cache its workers share: drop --no-cache "
                         "(and give --cache DIR on storage every worker sees)")
    if args.workers is not None and not 1 <= args.workers <= 256:
        raise UsageError("--workers must be 1 to 256")
    from animsynth.runtime.distributed import DaskBackend, close_client, dask_client

    address = None if args.dask == LOCAL_CLUSTER else args.dask
    try:
        client = dask_client(address, args.workers)
    except ImportError:
        raise UsageError("--dask needs dask.distributed: pip install 'animsynth[distributed]'") \
            from None
    except (OSError, TimeoutError) as error:
        raise UsageError(f"no Dask scheduler answers at {address}: {error}") from None
    print(f"animsynth: Dask dashboard at {client.dashboard_link}", file=sys.stderr)
    try:
        yield DaskBackend(client, plugin_modules())
    finally:
        close_client(client)


def writable_file(path: str, what: str) -> Path:
    """``path`` as a file the command can write later, checked before any work is done.

    Raises
    ------
    UsageError
        its folder is missing or not writable, or it names a folder.
    """
    target = Path(path)
    folder = target.parent if str(target.parent) else Path(".")
    if target.is_dir() or not folder.is_dir() or not os.access(folder, os.W_OK):
        raise UsageError(f"{what} {path!r} cannot be written: "
                         + ("it is a folder" if target.is_dir() else
                            f"the folder {str(folder)!r} does not exist or is not writable"))
    return target


def command_run(args) -> int:
    report = writable_file(args.report, "--report") if args.report else None
    with dask_backend(args) as backend:
        session = open_session(args, backend)
        refuse_writes_over_inputs(session, report)
        callbacks = [] if args.quiet else [ProgressPrinter(sys.stderr)]
        start = time.perf_counter()
        result = session.run(callbacks=callbacks)
    if report is not None:
        report.write_text(json.dumps(result.report, indent=2) + "\n")
    counts = {s: list(result.statuses.values()).count(s)
              for s in ("computed", "cached", "failed", "blocked")}
    if not args.quiet:
        print(", ".join(f"{n} {s}" for s, n in counts.items() if n)
              + f" in {time.perf_counter() - start:.2f}s", file=sys.stderr)
    internal = [f for f in result.failures if not f.bad_input]
    for failure in result.failures:
        print(f"animsynth: {args.graph}: {failure}", file=sys.stderr)
    for failure in internal:
        traceback.print_exception(failure.error, file=sys.stderr)
    if internal:
        return EXIT_INTERNAL
    return EXIT_BAD_INPUT if result.failures else EXIT_OK


def command_sweep(args) -> int:
    from animsynth.runtime.sweep import read_sweep, run_variants, summary_table

    report = writable_file(args.report, "--report") if args.report else None
    variants = read_sweep(args.sweep)
    with dask_backend(args) as backend:
        session = open_session(args, backend)
        refuse_writes_over_inputs(session, report)
        together = None
        if backend is not None:
            from animsynth.runtime.distributed import run_together as together
        callbacks = [] if args.quiet else [ProgressPrinter(sys.stderr)]
        results = run_variants(args.graph, variants, session, callbacks, together)
    if report is not None:
        report.write_text(json.dumps({"variants": [r.record() for r in results]}, indent=2) + "\n")
    print(summary_table(results), file=sys.stderr)
    return EXIT_INTERNAL if any(not r.ok for r in results) else EXIT_OK


def refuse_writes_over_inputs(session: Session, report: Path | None) -> None:
    """Refuse a ``--report`` file or a cache folder that would write over an input.

    Raises
    ------
    GraphError
        naming the option and the input it would destroy; nothing has run.
    """
    extra = {}
    if report is not None:
        extra["--report"] = Written((str(report.resolve()),))
    if session.disk is not None:
        root = resolved(session.disk.root)
        extra["the cache folder"] = Written((str(root / "objects" / "00" / "entry.json"),),
                                            str(root), re.escape(str(root) + os.sep) + ".*")
    problems = overwrite_problems(session.graph, extra)
    if problems:
        raise GraphError([p for p in problems if p.location in extra] or problems)


def command_plan(args) -> int:
    session = open_session(args)
    items = session.plan()
    if args.json:
        print(json.dumps({"nodes": [{"id": item.node_id, "type": item.type_id,
                                     "verdict": item.status, "reason": item.reason,
                                     "warnings": list(item.warnings)} for item in items]},
                         indent=2))
        return EXIT_OK
    for item in items:
        print(f"{item.node_id:<24} {item.type_id:<18} {item.status:<9} {item.reason}")
        for warning in item.warnings:
            print(f"  warning: {item.node_id}: {warning}")
    return EXIT_OK


def command_validate(args) -> int:
    graph = load_graph(args.graph, [parse_set(text) for text in args.set])
    print(f"{args.graph}: ok, {len(graph.nodes)} nodes")
    return EXIT_OK


DEMO_GRAPH = Path(__file__).resolve().parents[1] / "graphs" / "monster.json"


def command_demo(args) -> int:
    if not DEMO_GRAPH.is_file():
        raise UsageError(f"the demo graph is missing ({DEMO_GRAPH}); reinstall animsynth "
                         "from its source folder with `pip install -e .`")
    out = Path(args.out).resolve()
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as error:
        raise UsageError(f"--out {args.out!r}: cannot make that folder ({error.strerror or error})") \
            from None
    graph = load_graph(DEMO_GRAPH)
    written = redirect_outputs(graph, out)
    session = Session(graph, cache_dir=False if args.no_cache else None,
                      name=str(DEMO_GRAPH))
    result = session.run(callbacks=[ProgressPrinter(sys.stderr)])
    if result.failures:
        for failure in result.failures:
            print(f"animsynth: demo: {failure}", file=sys.stderr)
        written = [path for path in written if path.exists()]
        if written:
            print(f"The demo wrote {len(written)} files to {out} all the same:")
            for path in written:
                print(f"  {path.relative_to(out)}")
        # A missing system library (the pictures' open3d) is the machine's, not a bug.
        return EXIT_BAD_INPUT if all(f.bad_input for f in result.failures) else EXIT_INTERNAL
    print(f"The demo wrote {len(written)} files to {out}:")
    for path in written:
        print(f"  {path.relative_to(out)}")
    return EXIT_OK


def redirect_outputs(graph, folder: Path) -> list[Path]:
    """Point every file a graph writes into ``folder``, keeping the file names."""
    written = []
    for spec in graph.nodes.values():
        for name, param in registry.get(spec.type).params.items():
            if param.kind == "output_path" and spec.params.get(name):
                path = folder / Path(spec.params[name]).name
                spec.params[name] = str(path)
                written.append(path)
    return written


def command_bench(args) -> int:
    from animsynth.apps.bench import DEFAULT_DATA, run_bench

    if not 1 <= args.repeats <= 4:
        raise UsageError("--repeats must be 1 to 4 (the bench has 8 distinct scribble changes)")
    data = Path(args.data) if args.data else DEFAULT_DATA
    if args.distributed:
        from animsynth.apps.distributed_bench import run_distributed_bench

        if not (data / "horse-camel").is_dir():
            raise UsageError(f"--data {str(data)!r}: no horse-camel folder there (the "
                             "shared data of Sumner & Popovic); give its folder with --data")
        return run_distributed_bench(args.workers, args.repeats, data, args.json)
    return run_bench(args.sizes, data, args.repeats, args.json, args.profile)


STUDIO_CACHE = ".animsynth-cache"


def command_studio(args) -> int:
    try:
        import viser  # noqa: F401  (imported by the studio; checked first to say how to install it)
    except ImportError:
        raise UsageError("the studio needs viser: pip install viser") from None
    from animsynth.apps.studio import serve

    if not args.no_cache and args.cache is None:
        # The studio touches files only inside the graph's folder (SPEC section 8),
        # its cache included.
        args.cache = str(Path(args.graph).resolve().parent / STUDIO_CACHE)
    session = open_session(args)
    app = serve(session, args.host, args.port, Path(args.graph).name)
    print(f"animsynth studio: http://{args.host}:{app.port}/ (Ctrl-C to stop)", file=sys.stderr)
    try:
        app.stopped.wait()
    finally:
        app.stop()
    return EXIT_OK


def package_version() -> str:
    """The installed distribution's version (pyproject.toml's)."""
    from importlib.metadata import PackageNotFoundError, version

    try:
        return version("animsynth")
    except PackageNotFoundError:
        return "unknown (not installed)"


def command_cache(args) -> int:
    from animsynth.runtime.cache import DiskCache
    from animsynth.runtime.records import RunRecords
    from animsynth.runtime.session import default_cache_dir

    root = Path(args.cache) if args.cache else default_cache_dir()
    if root is None:
        raise UsageError("no home folder for the per-user cache; give --cache DIR")
    if not (root / "objects").is_dir():
        print(f"{root}: no cache there yet")
        return EXIT_OK
    cache = DiskCache(root)
    entries = cache.entries()
    if args.action == "info":
        size = sum(nbytes for _, _, nbytes in entries)
        print(f"{root}: {len(entries)} entries, {size / 2**20:.1f} MB "
              f"(limit {cache.max_bytes / 2**30:.0f} GB, least recently used evicted)")
        return EXIT_OK
    removed = cache.clear()
    RunRecords(root).clear()
    print(f"{root}: removed {removed} entries and the run records")
    return EXIT_OK


def command_nodes(args) -> int:
    if args.type is None:
        for type_id in registry.type_ids():
            node_type = registry.get(type_id)
            print(f"{type_id:<20} {node_type.summary()}")
        return EXIT_OK
    node_type = registry.get(args.type)
    if node_type is None:
        raise UsageError(f"unknown node type {args.type!r}"
                         + registry.suggest(args.type, registry.type_ids()))
    print(describe_node_type(node_type))
    return EXIT_OK


def describe_node_type(node_type) -> str:
    """The catalog entry of a node type: doc, ports and parameters."""
    lines = [f"{node_type.type_id} (version {node_type.version}, cache {node_type.cache})", ""]
    lines += ["  " + line for line in (node_type.__doc__ or "").strip().splitlines()]
    lines += ["", "inputs:"] + ([
        f"  {name:<16} {port.type}{' (optional)' if port.optional else ''}"
        f"{' (list)' if port.many else ''}  {port.doc}"
        for name, port in node_type.inputs.items()] or ["  (none)"])
    lines += ["outputs:"] + [
        f"  {name:<16} {port.type}{' (memory only)' if port.memory_only else ''}  {port.doc}"
        for name, port in node_type.outputs.items()]
    lines += ["params:"] + ([f"  {name:<16} {param.describe()}\n  {'':<16} {param.doc}"
                             for name, param in node_type.params.items()] or ["  (none)"])
    return "\n".join(lines)


COMMANDS = {"run": command_run, "plan": command_plan, "validate": command_validate,
            "nodes": command_nodes, "demo": command_demo, "bench": command_bench,
            "studio": command_studio, "cache": command_cache, "sweep": command_sweep}

if __name__ == "__main__":
    sys.exit(main())
