"""Request bodies and answers of the REST API (pydantic models), and the limits they enforce.

The request models are strict (no extra fields, no type coercion) and bound every number, so a malformed
request is a 422 ``InvalidQuery`` before any handler runs. The response models document the answers in
``/openapi.json`` (the fuzz test checks answers against them); the handlers build plain JSON themselves,
for speed. Units: metres in the twin's local frame, dBm for power.
"""

from __future__ import annotations

from typing import Annotated, Any, Literal, Union

from pydantic import BaseModel, ConfigDict, Field

from ...routing import OBJECTIVES

COORD_LIMIT_M = 1.0e6  # |x|, |y| accepted by the schema; points off the map then get OutOfBounds
MAX_REPLAN = 10  # routes re-planned with one event request

OBJECTIVE_NAMES: tuple[str, ...] = tuple(OBJECTIVES)
ObjectiveName = Literal[OBJECTIVE_NAMES]  # type: ignore[valid-type]

# ----------------------------------------------------------------------------- request models
Coord = Annotated[float, Field(ge=-COORD_LIMIT_M, le=COORD_LIMIT_M, allow_inf_nan=False)]
Point = Annotated[list[Coord], Field(min_length=2, max_length=2, description="[x, y] in metres, local frame")]
Point3 = Annotated[list[Coord], Field(min_length=3, max_length=3, description="[x, y, z] in metres, local frame")]
BsName = Annotated[str, Field(min_length=1, max_length=64, description="base-station name")]


class _Strict(BaseModel):
    model_config = ConfigDict(extra="forbid", strict=True)


class RouteOptions(_Strict):
    """Options shared by every route request (see :meth:`ctmap.routing.Grid.route`)."""

    threshold_dbm: float = Field(-100.0, ge=-200.0, le=50.0, description="outage threshold T, dBm")
    max_detour: float | None = Field(
        None, ge=0.0, le=10.0, description="at most this share longer than the shortest route (0.2 = +20%)"
    )
    lam: float = Field(1.0, ge=0.0, le=1.0e4, description="lambda of the balanced objective")
    snap: bool = Field(False, description="move each point to the nearest cell of the main walkable area (the largest "
                       "area every route reaches: out of buildings and enclosed courtyards) within snap_radius")
    snap_radius: float = Field(25.0, gt=0.0, le=500.0, description="largest snap distance, metres")
    wgs84: bool = Field(False, description="also return the geometry in WGS84 (georeferenced twins only)")


class AvoidArea(_Strict):
    name: str = Field("area", max_length=100)
    polygon: list[Point] = Field(min_length=3, max_length=2000, description="exterior ring, [x, y] metres")


ModeName = Literal["grid", "network", "auto"]
MODE_DOC = ("grid: any walkable cell (the default, as before); network: along the OSM walking network stored with "
            "the twin (turn-by-turn instructions); auto: network when the twin has one")


class RouteBody(RouteOptions):
    start: Point
    end: Point
    objective: ObjectiveName = "inverse-signal"
    mode: ModeName = Field("grid", description=MODE_DOC)
    via: list[Point] = Field(default_factory=list, max_length=10, description="points to pass, in order")
    avoid: list[AvoidArea] = Field(default_factory=list, max_length=20, description="areas never entered")


class CompareBody(RouteOptions):
    start: Point
    end: Point
    objectives: list[ObjectiveName] | None = Field(
        None, min_length=1, max_length=len(OBJECTIVE_NAMES), description="default: every objective"
    )
    mode: ModeName = Field("grid", description=MODE_DOC)


class AskBody(_Strict):
    query: str = Field(min_length=1, max_length=500, description="a route request in words")
    snap: bool = Field(False, description="move a point inside a building to the nearest walkable cell")


class SetPower(_Strict):
    type: Literal["set_power"]
    bs: BsName
    power_dbm: float = Field(ge=-30.0, le=80.0)


class DisableBs(_Strict):
    type: Literal["disable_bs"]
    bs: BsName


class EnableBs(_Strict):
    type: Literal["enable_bs"]
    bs: BsName


class MoveBs(_Strict):
    type: Literal["move_bs"]
    bs: BsName
    position_m: Point3
    look_at_m: Point3 | None = None


class Box(_Strict):
    center_m: Point
    size_m: list[Annotated[float, Field(gt=0.0, le=1000.0)]] = Field(
        min_length=3, max_length=3, description="[width, depth, height] metres"
    )
    yaw_deg: float = Field(0.0, ge=-360.0, le=360.0)


ObstacleName = Annotated[str, Field(min_length=1, max_length=64, pattern=r"^[A-Za-z0-9_.-]+$")]


class AddObstacle(_Strict):
    type: Literal["add_obstacle"]
    name: ObstacleName
    polygon_m: list[Point] | None = Field(None, min_length=3, max_length=200)
    box: Box | None = None
    height_m: float | None = Field(None, gt=0.0, le=500.0)
    material: str = Field("metal", min_length=1, max_length=32)


class RemoveObstacle(_Strict):
    type: Literal["remove_obstacle"]
    name: ObstacleName


Event = Annotated[
    Union[SetPower, DisableBs, EnableBs, MoveBs, AddObstacle, RemoveObstacle], Field(discriminator="type")
]


class RouteSpec(_Strict):
    start: Point
    end: Point
    objective: ObjectiveName = "inverse-signal"


class EventsBody(_Strict):
    events: list[Event] = Field(min_length=1, max_length=16)
    replan: list[RouteSpec] = Field(default_factory=list, max_length=MAX_REPLAN)


class RollbackBody(_Strict):
    version: int = Field(ge=1, le=1_000_000, description="the version whose maps to restore")
    replan: list[RouteSpec] = Field(default_factory=list, max_length=MAX_REPLAN)


# ----------------------------------------------------------------------------- response models
# They document the answers in /openapi.json (and the fuzz test checks answers against them); the
# handlers build plain JSON themselves, for speed.
Num = float | None  # null where a value does not exist (e.g. no signal layer)


class ErrorBody(BaseModel):
    code: str = Field(description="a stable word: InvalidQuery, OutOfBounds, InsideBuilding, NoRoute, ...")
    message: str = Field(description="what is wrong and what to do about it")
    details: dict[str, Any] | None = None


class LineString(BaseModel):
    type: Literal["LineString"]
    coordinates: list[Annotated[list[float], Field(min_length=2, max_length=2)]] = Field(min_length=2)


class RouteProperties(BaseModel):
    objective: ObjectiveName
    cost: Num
    stats: dict[str, Num] = Field(description="the statistics of ctmap route --json (metres, dBm, mW)")
    snap: dict[str, float] = Field(description="how far start and end were moved, metres")
    twin_version: int
    rss_dbm: list[Num] = Field(description="RSS at each point of the geometry, dBm")
    distance_m: list[float] = Field(description="distance along the route at each point, metres")
    wgs84: LineString | None = Field(None, description="the geometry as (lon, lat), when asked for")
    mode: ModeName | None = Field(None, description="network for a route along the streets (absent: grid)")
    instructions: list[dict[str, Any]] | None = Field(
        None, description="network mode: turn-by-turn steps {text, street, turn, distance_m, mean_rss_dbm, min_rss_dbm}")


class RouteFeature(BaseModel):
    type: Literal["Feature"]
    geometry: LineString
    properties: RouteProperties


class RouteCollection(BaseModel):
    type: Literal["FeatureCollection"]
    twin_version: int
    features: list[RouteFeature]


class Health(BaseModel):
    status: Literal["ok"]
    ctmap_version: str
    twin: str
    twin_version: int
    uptime_s: float
    live_updates: bool
    pid: int
    ready: bool
    writes: Literal["token", "anonymous", "off"]
    writes_enabled: bool
    workers: int
    shared_log: bool
    twin_since: float
    version_times: dict[str, float]


class PointRss(BaseModel):
    x: float
    y: float
    cell: list[int]
    walkable: bool
    rss_dbm: float
    covered: bool
    serving_bs: str | None
    sinr_db: float
    per_bs_dbm: dict[str, float]
    twin_version: int


class AskAnswer(BaseModel):
    request: dict[str, Any]
    route: dict[str, Any] | None
    answer: str
    warnings: list[str]


class UpdateAnswer(BaseModel):
    twin_version: int
    previous_version: int
    applied: list[dict[str, Any]] = Field(description="the update engine's record of each event")
    update_s: float
    replan_s: float
    routes: list[dict[str, Any]] = Field(description="re-planned routes: changed, deltas, the new route")
    changed: int
    base_stations: list[dict[str, Any]]
