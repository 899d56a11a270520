"""Module 1-2 of CTMap: an area becomes a radio digital twin.

- :mod:`ctmap.twin.model`: :class:`Twin`, :class:`BaseStation`, :class:`Landmark` (arrays + manifest,
  derived signal layers); :mod:`ctmap.twin.store`: atomic save / validated load of twin directories.
- Builder: :mod:`~ctmap.twin.osm` (footprints, heights, windows), :mod:`~ctmap.twin.mesh` (extrusion,
  PLY), :mod:`~ctmap.twin.scene` (Mitsuba XML, ITU materials), :mod:`~ctmap.twin.radio` (Sionna RT
  radio maps, post-processing, convergence), :mod:`~ctmap.twin.build` (:func:`build_twin`),
  :mod:`~ctmap.twin.figures`, :mod:`~ctmap.twin.export` (GeoTIFF), :mod:`~ctmap.twin.validate`
  (LOS physics check).
- Live updates: :class:`LiveTwin` (:mod:`ctmap.twin.live`: events applied as new versions, version log,
  rollback), :mod:`~ctmap.twin.events` (event validation, obstacle geometry), :mod:`~ctmap.twin.retrace`
  (the scene and re-tracing), :mod:`~ctmap.twin.replan` (re-planning active routes);
  :mod:`ctmap.twin.updates`: the older in-place functions and ``twin.apply`` / ``rollback`` / ``versions``.
- :mod:`ctmap.twin.synthetic`: an analytic stand-in for fast tests of the layers above.

Sionna RT is imported only when a scene is loaded or rays are traced.
"""

from . import updates  # noqa: F401  (installs Twin.apply, Twin.rollback, Twin.versions)
from .build import build_twin  # noqa: F401
from .live import LiveTwin  # noqa: F401
from .model import BaseStation, Landmark, Twin  # noqa: F401
