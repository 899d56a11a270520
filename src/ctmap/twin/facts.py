"""The facts of a twin as ``ctmap twin info --json`` prints them and ``GET /api/twin`` serves them."""

from __future__ import annotations

from .store import FORMAT_VERSION


def twin_info(twin) -> dict:
    """The facts printed by ``ctmap twin info --json`` and served at ``GET /api/twin``."""
    m = twin.manifest
    return {
        "name": m.get("name", ""),
        "version": twin.version,
        "format_version": m.get("format_version", FORMAT_VERSION),
        "grid": {"nx": twin.nx, "ny": twin.ny, "cell_size_m": twin.cell_size},
        "frequency_hz": twin.frequency_hz,
        "base_stations": [
            {
                "name": bs.name,
                "position_m": [float(v) for v in bs.position_m],
                "power_dbm": float(bs.power_dbm),
                "enabled": bool(bs.enabled),
                "mount": bs.mount,
            }
            for bs in twin.base_stations
        ],
        "walkable_fraction": twin.walkable_fraction,
        "walkable_layers": twin.walkable_layers,
        "coverage_fraction": twin.coverage_fraction,
        "rss_floor_dbm": twin.rss_floor_dbm,
        "crs": twin.crs,
        "origin_utm_m": m.get("crs", {}).get("origin_utm_m"),
        "source": m.get("source", {}),
        "raytracing": m.get("raytracing", {}),
        "convergence": m.get("convergence", {}),
        "timings_s": m.get("timings_s", {}),
        "landmarks": len(twin.landmarks),
        "obstacles": [o["name"] for o in m.get("obstacles", [])],
        "events": len(m.get("events", [])),
        "network": ({k: m["network"][k] for k in ("nodes", "edges", "length_m", "source")}
                    if twin.has_network else None),
    }
