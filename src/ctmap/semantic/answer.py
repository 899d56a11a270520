"""Grounded explanations: a short answer built only from the numbers of the route and the shortest route.

Example: "From Kiasma to Ateneum Art Museum: 412 m, 9% longer than the shortest route (378 m); mean
-71 dBm vs -83 dBm, never below -95 dBm (the shortest route drops to -121 dBm); it avoids the weak
stretch of the shortest route near Building C."
"""

from __future__ import annotations

import numpy as np

AVOID_MARGIN_DB = 3.0  # the route "avoids the shadow" when its weakest point is this much stronger
NEAR_LANDMARK_M = 60.0  # a weak stretch is named after a landmark within this distance


def _place(twin, xy) -> str:
    """'near <landmark>' for the landmark closest to ``xy`` (metres) within NEAR_LANDMARK_M, else 'around (x, y)'."""
    best, dist = None, np.inf
    for lm in twin.landmarks:
        d = float(np.hypot(lm.position_m[0] - xy[0], lm.position_m[1] - xy[1]))
        if d < dist:
            best, dist = lm, d
    if best is not None and dist <= NEAR_LANDMARK_M:
        return f"near {best.name}"
    return f"around ({xy[0]:.0f}, {xy[1]:.0f})"


def _endpoint(request, role: str) -> str:
    name = request.landmarks.get(role)
    if name:
        return name
    p = request.start if role == "start" else request.end
    return f"({p[0]:g}, {p[1]:g})"


def grounded_answer(twin, route, shortest, request, *, source: str = "") -> str:
    """One or two sentences about ``route`` against ``shortest`` (both :class:`ctmap.routing.Route`).

    Every number is taken from the two routes' statistics: length (m) and its excess over the
    shortest route (%), mean and minimum signal (dBm), metres below the request's threshold, and the
    place where the shortest route is weakest when this route stays clearly stronger there. Via
    points and areas to avoid are said to be honoured ("avoids Stockmann as asked"); ``shortest`` is
    the shortest route between the two endpoints without them, so the excess length includes them.
    """
    st, ref = route.stats, shortest.stats
    L, L0 = float(st["length_m"]), float(ref["length_m"])
    head = f"From {_endpoint(request, 'start')} to {_endpoint(request, 'end')}"
    if source:
        head += f" ({source})"
    same = np.array_equal(np.asarray(route.path_m), np.asarray(shortest.path_m))  # grid or street routes alike
    if same:
        parts = [f"{L:.0f} m; this is also the shortest route"]
    else:
        pct = 100.0 * (L - L0) / L0 if L0 > 0 else 0.0
        if abs(pct) < 0.5:
            parts = [f"{L:.0f} m, as long as the shortest route"]
        else:
            parts = [f"{L:.0f} m, {pct:.0f}% longer than the shortest route ({L0:.0f} m)"]
    via, avoid = list(getattr(request, "via", []) or []), list(getattr(request, "avoid", []) or [])
    if getattr(route, "mode", "grid") == "network":
        parts.append(f"along the streets, {len(route.instructions) - 1} steps")
    if via:
        parts.append("via " + ", ".join(_place(twin, p).removeprefix("near ") for p in via) + " as asked")
    if avoid:
        parts.append("avoids " + " and ".join(dict.fromkeys(a["name"] for a in avoid)) + " as asked")
    mean, mn = st.get("mean_rss_dbm"), st.get("min_rss_dbm")
    if mean is not None and mn is not None:
        if same:
            parts.append(f"mean {mean:.0f} dBm, never below {mn:.0f} dBm")
        else:
            nd = 0 if abs(round(mean) - round(ref["mean_rss_dbm"])) >= 1 else 1  # show the difference
            parts.append(f"mean {mean:.{nd}f} dBm vs {ref['mean_rss_dbm']:.{nd}f} dBm, never below {mn:.0f} dBm "
                         f"(the shortest route drops to {ref['min_rss_dbm']:.0f} dBm)")
    if request.threshold_dbm is not None or request.objective == "coverage":
        t = request.threshold_dbm if request.threshold_dbm is not None else -100.0
        parts.append(f"{st['outage_m']:.0f} m below {t:.0f} dBm" + ("" if same else f" vs {ref['outage_m']:.0f} m"))
    if request.max_detour is not None:
        parts.append(f"within the {100 * request.max_detour:.0f}% detour limit")
    text = f"{head}: " + ", ".join(parts[:1]) + ("; " + "; ".join(parts[1:]) if len(parts) > 1 else "")
    if not same and mn is not None and ref.get("min_rss_dbm") is not None and mn >= ref["min_rss_dbm"] + AVOID_MARGIN_DB:
        rss = shortest.rss_dbm
        k = int(np.argmin(rss))
        text += f"; it avoids the weak stretch of the shortest route {_place(twin, shortest.path_m[k])}"
    return text + "."
