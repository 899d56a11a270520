"""Module 1-2 of CTMap: an area becomes a radio digital twin.

- :mod:`ctmap.twin.model`: :class:`Twin`, :class:`BaseStation`, :class:`Landmark` (arrays + manifest,
  derived signal layers); :mod:`ctmap.twin.store`: atomic save / validated load.
- Builder: :mod:`~ctmap.twin.osm` (footprints, heights, windows), :mod:`~ctmap.twin.mesh` (extrusion,
  PLY), :mod:`~ctmap.twin.scene` (Mitsuba XML, ITU materials), :mod:`~ctmap.twin.radio` (Sionna RT
  radio maps, post-processing, convergence), :mod:`~ctmap.twin.build` (:func:`build_twin`),
  :mod:`~ctmap.twin.figures`, :mod:`~ctmap.twin.export` (GeoTIFF), :mod:`~ctmap.twin.validate`
  (LOS physics check).
- :mod:`ctmap.twin.updates`: live events, versions, rollback, re-planning.
- :mod:`ctmap.twin.synthetic`: an analytic stand-in for fast tests of the layers above.
"""

from .model import BaseStation, Landmark, Twin  # noqa: F401


def build_twin(*args, **kwargs):
    """Build a twin (see :func:`ctmap.twin.build.build_twin`); imported lazily (Sionna is heavy)."""
    from .build import build_twin as _build

    return _build(*args, **kwargs)
