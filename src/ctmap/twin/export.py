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
