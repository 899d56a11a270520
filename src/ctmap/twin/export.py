"""GeoTIFF export of a twin's layers for GIS tools (QGIS, GDAL).

The file has three float32 bands (planar): best-server RSS in dBm (floor value where no coverage),
the serving BS index (-1 none) and the walkable mask (1/0). Rows run north to south as GIS tools
expect (the twin's arrays are flipped). Georeferencing uses the GeoTIFF tags ModelPixelScale
(33550), ModelTiepoint (33922, the north-west corner in UTM metres) and GeoKeyDirectory (34735:
projected model, pixel-is-area, ProjectedCSType = the twin's UTM EPSG code), plus GDAL_NODATA (42113).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from ..errors import InvalidInput
from ..fileio import write_atomic


def geotiff_tags(twin) -> list[tuple]:
    """The GeoTIFF tags (code, dtype, count, value, writeonce) locating the twin's raster in its CRS."""
    crs = twin.manifest.get("crs") or {}
    epsg, origin = crs.get("epsg"), crs.get("origin_utm_m")
    if not epsg or origin is None:
        raise InvalidInput("this twin is not georeferenced (built from a scene without a CRS); GeoTIFF needs a CRS")
    code = int(str(epsg).split(":")[-1])
    c = twin.cell_size
    x0, y0 = float(origin[0]), float(origin[1])
    top = y0 + twin.ny * c
    geokeys = [1, 1, 0, 3, 1024, 0, 1, 1, 1025, 0, 1, 1, 3072, 0, 1, code]
    return [
        (33550, "d", 3, (c, c, 0.0), True),
        (33922, "d", 6, (0.0, 0.0, 0.0, x0, top, 0.0), True),
        (34735, "H", len(geokeys), tuple(geokeys), True),
        (42113, "s", 0, f"{twin.rss_floor_dbm:g}", True),
    ]


def write_geotiff(twin, path) -> Path:
    """Write the twin's RSS / serving / walkable layers as a GeoTIFF at ``path`` (atomically)."""
    import tifffile  # lazy: only GeoTIFF export needs it

    path = Path(path)
    if not path.parent.exists():
        raise InvalidInput(f"folder '{path.parent}' does not exist")
    tags = geotiff_tags(twin)
    data = np.stack([twin.rss_dbm, twin.serving_bs.astype(np.float32), twin.walkable.astype(np.float32)])[:, ::-1, :]
    write_atomic(path, lambda tmp: tifffile.imwrite(
        tmp, np.ascontiguousarray(data, dtype=np.float32), planarconfig="separate", photometric="minisblack",
        extratags=tags, metadata=None, description="ctmap twin: band 1 RSS dBm, band 2 serving BS, band 3 walkable"))
    return path


def read_geotiff(path) -> tuple[np.ndarray, dict]:
    """Read back a GeoTIFF written by :func:`write_geotiff`: (bands [3, ny, nx] north-up, geo tags)."""
    import tifffile  # lazy: only GeoTIFF export needs it

    with tifffile.TiffFile(path) as tf:
        page = tf.pages[0]
        tags = {t.code: t.value for t in page.tags.values() if t.code in (33550, 33922, 34735, 42113)}
        return page.asarray(), tags


# --------------------------------------------------------------------------- GPX
GPX_NS = "http://www.topografix.com/GPX/1/1"


def gpx_document(routes, twin, *, name: str = "CTMap route") -> str:
    """GPX 1.1 text of one or more routes (WGS84): per route a ``<rte>`` whose ``<rtept>`` are the
    starts of its instruction steps (``<name>``/``<desc>`` the instruction) when it has them, and a
    ``<trk>`` of its full polyline. Metadata names the twin, its version and the objective."""
    from xml.sax.saxutils import escape

    crs = twin.manifest.get("crs") or {}
    if not crs.get("epsg") or crs.get("origin_utm_m") is None:
        raise InvalidInput("this twin is not georeferenced (no CRS recorded); GPX needs WGS84 coordinates")

    def pt(tag, lonlat, inner=""):
        return f'<{tag} lat="{lonlat[1]:.8f}" lon="{lonlat[0]:.8f}">{inner}</{tag}>'

    out = ['<?xml version="1.0" encoding="UTF-8"?>',
           f'<gpx version="1.1" creator="CTMap" xmlns="{GPX_NS}">',
           f"<metadata><name>{escape(name)}</name><desc>{escape(twin.manifest.get('name', ''))}, twin version "
           f"{twin.version}</desc></metadata>"]
    trks = []  # the schema wants every <rte> before the first <trk>
    for k, r in enumerate(routes):
        path = np.asarray(r.path_m, float)
        ll = twin.local_to_wgs84(path)
        label = escape(f"{r.objective} ({getattr(r, 'mode', 'grid')}) {k + 1}")
        steps = getattr(r, "instructions", None)
        out.append(f"<rte><name>{label}</name>")
        if steps:
            starts = np.cumsum([0.0] + [s["distance_m"] for s in steps[:-1]])
            seg = np.hypot(*np.diff(path, axis=0).T)
            along = np.concatenate([[0.0], np.cumsum(seg)])
            for s, d in zip(steps, starts):
                i = min(int(np.searchsorted(along, d - 1e-6)), len(path) - 1)
                out.append(pt("rtept", ll[i], f"<name>{escape(s['turn'])}</name><desc>{escape(s['text'])}</desc>"))
        else:
            out += [pt("rtept", ll[0]), pt("rtept", ll[-1])]
        out.append("</rte>")
        trks.append(f"<trk><name>{label}</name><trkseg>" + "".join(pt("trkpt", p) for p in ll) + "</trkseg></trk>")
    out += trks
    out.append("</gpx>")
    return "\n".join(out) + "\n"


def write_gpx(routes, twin, path) -> Path:
    """Write :func:`gpx_document` to ``path`` atomically."""
    return write_atomic(path, gpx_document(routes, twin))
