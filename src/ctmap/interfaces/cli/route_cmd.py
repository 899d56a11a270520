"""``ctmap route`` and ``ctmap compare``: routes over a twin (or a Moving AI map) from the shell."""

from __future__ import annotations

import json
from pathlib import Path

import typer

from ...errors import InvalidInput
from ...fileio import write_atomic
from ...twin import batch, export, planner
from ...twin.model import Twin
from .common import echo_json, guard, parse_point

OBJECTIVE_HELP = "shortest, paper, inverse-signal, widest, coverage or balanced"


def load_grid(path: Path):
    """``(grid, twin)`` for a twin directory, or ``(grid, None)`` for a Moving AI ``.map`` file."""
    from ...routing import Grid  # lazy: numba and the compiled kernels, about 1 s at import

    if path.is_file() and path.suffix == ".map":
        return Grid.from_movingai(path), None
    twin = Twin.load(path)
    return twin.grid(), twin


def _fmt(v, spec: str = ".1f") -> str:
    return "-" if v is None else format(v, spec)


def stats_table(routes: dict) -> str:
    """A readable table: one row per route, the main statistics as columns."""
    cols = [("length_m", "length m", ".1f"), ("mean_rss_dbm", "mean dBm", ".1f"), ("min_rss_dbm", "min dBm", ".1f"),
            ("p10_rss_dbm", "p10 dBm", ".1f"), ("cum_power_ratio", "power x", ".2f"),
            ("outage_m", "outage m", ".1f"), ("handovers", "handovers", "d")]
    head = f"{'objective':<15}{'cost':>12}" + "".join(f"{h:>11}" for _, h, _ in cols)
    lines = [head, "-" * len(head)]
    for name, r in routes.items():
        st = r.stats
        lines.append(f"{name:<15}{r.cost:>12.5g}" + "".join(f"{_fmt(st[k], f):>11}" for k, _, f in cols))
    return "\n".join(lines)


MODE_HELP = ("network: along the OSM walking network stored with the twin; grid: over any walkable cell; "
             "default: network when the twin has one, else grid")


def _echo_route(r) -> None:
    typer.echo(stats_table({r.objective: r}))
    moved = [f"{w} moved {r.snap[k]:.1f} m" for w, k in (("start", "start_m"), ("end", "end_m")) if r.snap[k] > 0]
    if moved:
        typer.echo(("snapped onto the streets: " if getattr(r, "mode", "grid") == "network" else "snapped: ")
                   + ", ".join(moved))
    if "lam" in r.info:
        typer.echo(f"max detour {r.info['max_detour']:.0%}: balanced route with lambda = {r.info['lam']:.4g}")
    for i, st in enumerate(getattr(r, "instructions", None) or [], 1):
        typer.echo(f"{i:>3}. {st['text']}")


def route(
    twin_dir: Path = typer.Argument(..., help="twin directory (from 'ctmap twin build') or a Moving AI .map file"),
    start: str = typer.Option(..., "--from", help="start X,Y in metres (local frame)"),
    end: str = typer.Option(..., "--to", help="destination X,Y in metres (local frame)"),
    objective: str = typer.Option("inverse-signal", "--objective", help=OBJECTIVE_HELP),
    mode: str = typer.Option(None, "--mode", help=MODE_HELP),
    via: list[str] = typer.Option(None, "--via", help="pass through X,Y (metres; repeat for several, in order)"),
    avoid: Path = typer.Option(None, "--avoid", help="GeoJSON polygons never to enter (WGS84, or \"frame\": \"local\" metres)"),
    alternatives: int = typer.Option(1, "--alternatives", help="up to K distinct routes (along the streets: a penalty rule; on the grid: each avoids the cells of the ones before)"),
    snap: bool = typer.Option(False, "--snap", help="grid mode: move a point outside the map or in a building to the nearest walkable cell"),
    snap_radius: float = typer.Option(25.0, "--snap-radius", help="largest snap distance, metres (network mode: onto a street)"),
    threshold: float = typer.Option(-100.0, "--threshold", help="outage threshold in dBm (coverage objective, statistics)"),
    lam: float = typer.Option(1.0, "--lam", help="weight of signal weakness in the balanced objective"),
    max_detour: float = typer.Option(None, "--max-detour", help="grid mode: at most this fraction longer than shortest (0.2 = 20%)"),
    as_json: bool = typer.Option(False, "--json", help="print the route as JSON"),
    geojson: Path = typer.Option(None, "--geojson", help="also write the route as GeoJSON to this file"),
    gpx: Path = typer.Option(None, "--gpx", help="also write the route as GPX 1.1 (WGS84) to this file"),
) -> None:
    """Plan one route and print it (a table and, along the streets, turn-by-turn steps; JSON with --json)."""
    a, b = parse_point(start, "--from"), parse_point(end, "--to")
    if twin_dir.is_file() and twin_dir.suffix == ".map":
        if mode == "network" or via or avoid or gpx:
            raise InvalidInput("a Moving AI map has no streets, no CRS and no named areas: give only --from/--to")
        grid, _ = load_grid(twin_dir)
        routes = [grid.route(a, b, objective=objective, snap=snap, snap_radius=snap_radius, threshold_dbm=threshold,
                             lam=lam, max_detour=max_detour)]
        twin = None
    else:
        twin = Twin.load(twin_dir)
        areas = planner.read_avoid(avoid, twin) if avoid is not None else []
        routes = planner.plan_routes(twin, a, b, objective, mode=mode, via=[parse_point(v, "--via") for v in via or ()],
                                     avoid=areas, alternatives=alternatives, snap=snap, snap_radius=snap_radius,
                                     threshold_dbm=threshold, lam=lam, max_detour=max_detour)
    if geojson is not None:
        docs = [r.to_geojson(twin) for r in routes]
        doc = docs[0] if len(docs) == 1 else {"type": "FeatureCollection",
                                              "features": [dict(f, properties={**f["properties"], "alternative": i})
                                                           for i, d in enumerate(docs) for f in d["features"]]}
        write_atomic(geojson, lambda p: p.write_text(json.dumps(doc)))
    if gpx is not None:
        export.write_gpx(routes, twin, gpx)
    if as_json:
        echo_json(routes[0].to_dict() if len(routes) == 1 else
                  {"alternatives": [r.to_dict() for r in routes], "rule": routes[0].info.get("alternatives_rule")})
        return
    for i, r in enumerate(routes):
        if len(routes) > 1:
            typer.echo(f"\nalternative {i + 1} of {len(routes)}")
        _echo_route(r)
    for what, p in (("GeoJSON", geojson), ("GPX", gpx)):
        if p is not None:
            typer.echo(f"{what} written to {p}")


def compare(
    twin_dir: Path = typer.Argument(..., help="twin directory (from 'ctmap twin build')"),
    start: str = typer.Option(..., "--from", help="start X,Y in metres (local frame)"),
    end: str = typer.Option(..., "--to", help="destination X,Y in metres (local frame)"),
    snap: bool = typer.Option(False, "--snap", help="snap points outside the map or in buildings"),
    snap_radius: float = typer.Option(25.0, "--snap-radius", help="largest snap distance, metres"),
    threshold: float = typer.Option(-100.0, "--threshold", help="outage threshold in dBm"),
    lam: float = typer.Option(1.0, "--lam", help="weight of signal weakness in the balanced objective"),
    figure: Path = typer.Option(Path("compare.png"), "--figure", help="where to write the PNG figure"),
    as_json: bool = typer.Option(False, "--json", help="print {objective: route JSON} instead of a table"),
    mode: str = typer.Option(None, "--mode", help=MODE_HELP),
) -> None:
    """Every objective side by side: a table and a figure of the routes and their signal profiles."""
    grid, twin = load_grid(twin_dir)
    a, b = parse_point(start, "--from"), parse_point(end, "--to")
    if twin is not None and planner.resolve_mode(twin, mode) == "network":
        from ...routing.objectives import OBJECTIVES  # lazy: numba (routing) at import

        routes = {o: planner.plan_routes(twin, a, b, o, mode="network", snap_radius=snap_radius,
                                         threshold_dbm=threshold, lam=lam)[0] for o in OBJECTIVES}
    else:
        if mode == "network":
            raise InvalidInput("a Moving AI map has no streets; use --mode grid")
        routes = grid.compare(a, b, snap=snap, snap_radius=snap_radius, threshold_dbm=threshold, lam=lam)
    from ...routing.plot import plot_compare  # lazy: numba (routing) at import, matplotlib on use

    plot_compare(grid, routes, figure, threshold)
    if as_json:
        echo_json({"routes": {k: r.to_dict() for k, r in routes.items()}, "figure": str(figure)})
        return
    typer.echo(stats_table(routes))
    typer.echo(f"figure written to {figure}")


def route_batch(
    twin_dir: Path = typer.Argument(..., help="twin directory (from 'ctmap twin build')"),
    pairs: Path = typer.Option(..., "--pairs", help="CSV or Parquet: id, start_x, start_y, end_x, end_y (metres) "
                                                    "or id, start_lon, start_lat, end_lon, end_lat"),
    objective: str = typer.Option("inverse-signal", "--objective", help=OBJECTIVE_HELP),
    out: Path = typer.Option(..., "--out", help="GeoParquet file to write (one row per pair)"),
    workers: int = typer.Option(None, "--workers", help="local Dask worker processes (default: one per core)"),
    scheduler: str = typer.Option(None, "--scheduler", help="existing Dask scheduler, tcp://HOST:PORT "
                                                            "(default $DASK_SCHEDULER_ADDRESS, else a local cluster)"),
    snap: bool = typer.Option(False, "--snap", help="move points outside the map or in a building to the nearest walkable cell"),
    threshold: float = typer.Option(-100.0, "--threshold", help="outage threshold in dBm (coverage objective, statistics)"),
    lam: float = typer.Option(1.0, "--lam", help="weight of signal weakness in the balanced objective"),
    mode: str = typer.Option(None, "--mode", help=MODE_HELP),
    snap_radius: float = typer.Option(25.0, "--snap-radius", help="network mode: largest snap distance onto a street, metres"),
) -> None:
    """Route every pair of a file on Dask into GeoParquet; a pair with no route is a row with its error code."""
    if out.suffix.lower() not in (".parquet", ".geoparquet"):
        raise InvalidInput(f"--out {out} must end in .parquet (GeoParquet is written)")
    twin = Twin.load(twin_dir)
    ids, xy = batch.read_pairs(pairs, twin)
    progress = lambda m: typer.echo(m, err=True)  # noqa: E731
    rows = batch.route_batch(twin_dir, ids, xy, objective, workers=workers, scheduler=scheduler,
                             options={"snap": snap, "threshold_dbm": threshold, "lam": lam, "snap_radius": snap_radius},
                             progress=progress, mode=mode)
    batch.write_geoparquet(rows, out, twin)
    failed = sum(1 for r in rows if r["error_code"])
    typer.echo(f"routed {len(rows) - failed} of {len(rows)} pairs ({failed} with no route: see error_code) -> {out}")


def register(app: typer.Typer) -> None:
    app.command("route")(guard(route))
    app.command("compare")(guard(compare))
    app.command("route-batch")(guard(route_batch))
