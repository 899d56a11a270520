"""The JSON answers of the REST API: plain JSON of NumPy data and the one error shape.

Owns :func:`jsonable` (the API's NaN-safe view of nested data; NumPy conversion is delegated to
:func:`ctmap.jsonutil.json_default`, the project's one ``default=`` hook), :func:`json_response` and
:func:`error_response` (``{"code": WORD, "message": sentence}``).
"""

from __future__ import annotations

import json
import math
from typing import Any

import numpy as np
from fastapi.responses import Response

from ...jsonutil import json_default


def jsonable(obj: Any) -> Any:
    """Plain JSON types for ``obj``: NumPy scalars/arrays unpacked, non-finite floats -> None.

    NumPy values are converted by :func:`ctmap.jsonutil.json_default`; what this adds is what a
    ``default=`` hook cannot do: JSON has no NaN or infinity, so the API answers ``null`` for them
    (a statistic that does not exist, RSS off the map). Objects with ``to_dict()`` are unpacked;
    anything else becomes its ``str``.
    """
    if isinstance(obj, dict):
        return {str(k): jsonable(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [jsonable(v) for v in obj]
    if isinstance(obj, np.ndarray):  # fast path: one tolist() per array
        if obj.dtype.kind == "f" and not np.isfinite(obj).all():
            return np.where(np.isfinite(obj), obj, None).tolist()
        if obj.dtype.kind in "fiub":
            return json_default(obj)
        return jsonable(json_default(obj))
    if isinstance(obj, float):  # np.float64 included
        return obj if math.isfinite(obj) else None
    if obj is None or isinstance(obj, (str, int)):  # bool is an int
        return obj
    if hasattr(obj, "to_dict"):
        return jsonable(obj.to_dict())
    try:
        return jsonable(json_default(obj))  # NumPy scalars, paths
    except TypeError:
        return str(obj)


def json_response(obj: Any, status_code: int = 200) -> Response:
    """A JSON response that never fails on numpy types or NaN (they become numbers / null)."""
    body = json.dumps(jsonable(obj), separators=(",", ":"), allow_nan=False)
    # X-CTMap-Worker and X-CTMap-Twin-Version are added to every answer by the request gate (.gate)
    return Response(body, status_code=status_code, media_type="application/json")


def error_response(code: str, message: str, status_code: int, details: dict | None = None) -> Response:
    """The one error shape of the API: ``{"code", "message"}`` (plus ``details`` when known)."""
    out = {"code": code, "message": message}
    if details:
        out["details"] = details
    return json_response(out, status_code)
