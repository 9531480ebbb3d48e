"""Setting up: ``warmup`` (compile the kernels ahead of time), ``sweeps`` and ``init`` (the shipped sweep files) and ``schema`` (their JSON Schema)."""

import json
from pathlib import Path
from typing import Annotated

import typer

from quadsmc.cli.base import JsonOpt, QuietOpt, command, user_errors


# ---------------------------------------------------------------------------
# the kernels' one-time compile (quadsmc/engine/warmup.py)
# ---------------------------------------------------------------------------
@command("warmup")
@user_errors
def warmup(
    sweeps: Annotated[list[str] | None, typer.Argument(
        metavar="[NAME|PATH]...", help="Sweeps to compile for: shipped names ('quadsweep sweeps') "
                                       "or sweep files. Default: the paper scenario (what "
                                       "'quadsweep simulate' and the amplitude study run).",
        show_default=False)] = None,
    quiet: QuietOpt = False, as_json: JsonOpt = False,
    law: Annotated[list[str] | None, typer.Option(
        "--law", metavar="LAW", help="Also compile this control law's drivers (repeatable): a "
                                     "name, PATH.py:NAME or MODULE:NAME (docs/laws.md). A sweep "
                                     "that names its laws compiles them without it.")] = None,
):
    """Compile the simulation kernels, or load them from numba's cache, and say which.

    The kernels are compiled per set of option loops (noise, motor lag, the
    baselines, ...): each sweep named compiles the ones its samples use, so a
    cluster image warms exactly what it will run. The first run after an
    install (or a change of quadsmc/core) compiles, about 25 s on this project's
    two-core machine for the paper scenario and more with options; later
    runs load the cache in about a second. Run it in a Docker image, a CI job or a Dask worker's start-up,
    with NUMBA_CACHE_DIR pointing at the cache to fill (docs/cluster.md).
    """
    from quadsmc.console import notice
    from quadsmc.engine.warmup import warm
    from quadsmc.study.definition import SweepDef
    named = []
    if law:                     # found and compiled alone first: a bad law before any compile
        from quadsmc.laws import resolve
        from quadsmc.laws.build import compile_law
        named = [resolve(x) for x in law]
        for lw in named:
            if not lw.builtin:
                compile_law(lw)
    targets: list[tuple[str, SweepDef | None]] = [(name, SweepDef.load(name))
                                                  for name in (sweeps or [])]   # bad names: before any compile
    done, laws_done = [], []
    for name, defn in targets or [("paper scenario", None)]:
        w = warm(notice(quiet), paths=None if defn is None else defn.paths)
        done.append((name, w))
        if not quiet and not as_json:
            how = "compiled" if w.compiled else "loaded from the cache"
            loops = ", ".join(w.paths) or "none"
            typer.echo(f"{name}: kernels {how} in {w.seconds:.1f} s (option loops: {loops}; "
                       f"cache: {w.cache_dir})")
        own = list(defn.user_laws) if defn is not None else []
        for lw in [x for x in named if not x.builtin] + own:
            from quadsmc.laws.run import warm as warm_law
            wl = warm_law(lw, notice(quiet), paths=w.mask)
            laws_done.append((name, lw.name, wl))
            if not quiet and not as_json:
                how = "compiled" if wl.compiled else "loaded from the cache"
                typer.echo(f"{name}: law {lw.name}: drivers {how} in {wl.seconds:.1f} s "
                           f"(cache: {wl.cache_dir})")
    if as_json:
        out = (done[0][1].as_dict() if not sweeps
               else {"sweeps": {name: w.as_dict() for name, w in done}})
        if laws_done:
            out["laws"] = [{"for": name, "law": lname, **wl.as_dict()}
                           for name, lname, wl in laws_done]
        typer.echo(json.dumps(out, indent=1))


# ---------------------------------------------------------------------------
# shipped sweep files (quadsmc/study/catalog.py) and their schema
# ---------------------------------------------------------------------------
@command("sweeps")
@user_errors
def sweeps_():
    """List the sweep files shipped with quadsmc, one line each.

    Run one with 'quadsweep run NAME'; copy one to edit with 'quadsweep init NAME'.
    """
    from quadsmc.study.catalog import describe
    rows = describe()
    w = max(len(n) for n, _, _ in rows)
    for name, kind, text in rows:
        tag = "" if kind == "sweep" else " [tuning: quadsweep tune]"
        typer.echo(f"{name:{w}}  {text}{tag}")


@command("init")
@user_errors
def init(
    name: Annotated[str, typer.Argument(metavar="NAME", help="A shipped sweep ('quadsweep sweeps').")],
    path: Annotated[Path | None, typer.Argument(
        metavar="PATH", help="File or folder to write (default: ./NAME.toml); never replaced.")] = None,
    quiet: QuietOpt = False,
):
    """Copy a shipped sweep file, comments and all, to edit and run
    ('quadsweep run my.toml' then runs the copy)."""
    from quadsmc.study.catalog import copy_template
    written = copy_template(name, path)
    if not quiet:
        typer.echo(f"wrote {written}; edit it, then: quadsweep run {written}")


@command("schema")
@user_errors
def schema():
    """Print the JSON Schema of sweep files (for editors: save it, point your TOML
    editor at it, e.g. a '#:schema sweep.schema.json' first line for Taplo)."""
    from quadsmc.study.schema import sweep_schema
    typer.echo(json.dumps(sweep_schema(), indent=1))
