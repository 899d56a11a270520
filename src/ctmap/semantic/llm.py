"""An LLM provider for route queries: any OpenAI-compatible chat endpoint through the ``openai`` client.

The LLM reads the query with the twin's landmarks in its instructions and answers with one call of
the ``plan_route`` tool, whose arguments follow :data:`ROUTE_REQUEST_SCHEMA`. Those arguments are
validated like user input (:func:`request_from_tool_arguments`): a landmark must exist and be named
in the query, every number must occur in the query, the objective must be known, and the result
goes through :class:`RouteRequest`'s checks. The planner, not the LLM, computes the route.

Configuration (:func:`load_config`), later sources winning: a TOML file (``CTMAP_LLM_CONFIG`` or
``~/.config/ctmap/llm.toml``, table ``[llm]`` with ``base_url``, ``api_key``, ``model``,
``timeout_s``), the environment (``CTMAP_LLM_BASE_URL``, ``CTMAP_LLM_API_KEY``, ``CTMAP_LLM_MODEL``),
then explicit arguments. Works with OpenAI, vLLM, Ollama and llama.cpp servers (``base_url`` such
as ``http://localhost:11434/v1``).
"""

from __future__ import annotations

import json
import math
import os
import re
import tomllib
from dataclasses import dataclass, field
from pathlib import Path

from ..errors import InvalidQuery, NotUnderstood, ProviderError
from .landmarks import landmark_score, match_landmark, normalize
from .request import OBJECTIVES, RouteRequest

DEFAULT_CONFIG_PATH = Path("~/.config/ctmap/llm.toml")
TOOL_NAME = "plan_route"

_POINT = {
    "type": "object",
    "description": "An endpoint: a landmark name from the list, local metres {x, y}, or {lat, lon} in degrees.",
    "properties": {
        "landmark": {"type": "string", "description": "exact name of a listed landmark"},
        "x": {"type": "number", "description": "metres east of the map origin"},
        "y": {"type": "number", "description": "metres north of the map origin"},
        "lat": {"type": "number"},
        "lon": {"type": "number"},
    },
    "additionalProperties": False,
}
ROUTE_REQUEST_SCHEMA = {
    "type": "object",
    "properties": {
        "understood": {"type": "boolean", "description": "false when the query is not a complete route request"},
        "missing": {"type": "string", "description": "what is missing or unclear, when understood is false"},
        "start": _POINT,
        "end": _POINT,
        "objective": {"type": "string", "enum": list(OBJECTIVES),
                      "description": "inverse-signal = strongest signal (default); shortest; widest = best weakest "
                                     "point; coverage = fewest metres below threshold_dbm; balanced; paper"},
        "threshold_dbm": {"type": ["number", "null"], "description": "signal floor in dBm, e.g. -90"},
        "max_detour": {"type": ["number", "null"], "description": "fraction: 0.2 = at most 20% longer than shortest"},
    },
    "required": ["understood"],
    "additionalProperties": False,
}


@dataclass
class LLMConfig:
    """Where and how to reach the chat endpoint."""

    base_url: str | None = None
    api_key: str | None = None
    model: str | None = None
    timeout_s: float = 30.0
    sources: list[str] = field(default_factory=list, compare=False)

    def require(self) -> "LLMConfig":
        """Raise ProviderError unless a model and an endpoint (or an API key for OpenAI) are set."""
        if not self.model:
            raise ProviderError("no LLM model configured; set CTMAP_LLM_MODEL or 'model' in the [llm] table of "
                                f"{DEFAULT_CONFIG_PATH}")
        if not self.base_url and not self.api_key:
            raise ProviderError("no LLM endpoint configured; set CTMAP_LLM_BASE_URL (e.g. http://localhost:11434/v1) "
                                "or CTMAP_LLM_API_KEY for OpenAI")
        return self


def load_config(path=None, **overrides) -> LLMConfig:
    """Read the LLM configuration: TOML file, then environment, then ``overrides`` (None ignored)."""
    cfg = LLMConfig()
    p = Path(path or os.environ.get("CTMAP_LLM_CONFIG") or DEFAULT_CONFIG_PATH).expanduser()
    if path is not None and not p.is_file():
        raise InvalidQuery(f"LLM config file '{p}' does not exist")
    if p.is_file():
        try:
            data = tomllib.loads(p.read_text())
        except (tomllib.TOMLDecodeError, UnicodeDecodeError) as e:
            raise InvalidQuery(f"LLM config file '{p}' is not valid TOML ({e})") from None
        table = data.get("llm", data)
        for key in ("base_url", "api_key", "model", "timeout_s"):
            if key in table:
                setattr(cfg, key, table[key])
        cfg.sources.append(str(p))
    for key, env in (("base_url", "CTMAP_LLM_BASE_URL"), ("api_key", "CTMAP_LLM_API_KEY"), ("model", "CTMAP_LLM_MODEL")):
        if os.environ.get(env):
            setattr(cfg, key, os.environ[env])
            cfg.sources.append(env)
    for key, value in overrides.items():
        if value is not None:
            if not hasattr(cfg, key):
                raise InvalidQuery(f"unknown LLM option '{key}'")
            setattr(cfg, key, value)
    cfg.timeout_s = float(cfg.timeout_s)
    return cfg


def make_client(config: LLMConfig):
    """An ``openai.OpenAI`` client for ``config`` (no retries: failures fall back quickly)."""
    import openai  # lazy: openai pulls httpx and pydantic (slow to import)

    config.require()
    return openai.OpenAI(base_url=config.base_url, api_key=config.api_key or "not-needed",
                         timeout=config.timeout_s, max_retries=0)


def instructions(twin) -> str:
    """The system message: the task, the map frame, and the twin's landmarks."""
    lines = [
        "You turn a pedestrian's route request on a city map into one call of the plan_route tool.",
        f"The map is {twin.nx * twin.cell_size:.0f} m east by {twin.ny * twin.cell_size:.0f} m north; local "
        "coordinates are metres from the south-west corner (x east, y north).",
        "Use only what the user wrote: copy coordinates exactly, use landmark names from the list below, and never "
        "invent numbers. If the start, the destination or the goal is unclear, call the tool with understood=false "
        "and say what is missing.",
        "Objectives: inverse-signal (strongest signal, the default), shortest, widest (best weakest point), coverage "
        "(fewest metres below threshold_dbm, for 'stay above X dBm'), balanced, paper (the paper's Algorithm 1). "
        "'no more than 20% longer' is max_detour 0.2.",
        "Landmarks (name | kind | aliases):",
    ]
    for lm in twin.landmarks:
        alias = ", ".join(lm.aliases)
        lines.append(f"- {lm.name} | {lm.kind}" + (f" | {alias}" if alias else ""))
    if not twin.landmarks:
        lines.append("- (none)")
    return "\n".join(lines)


def llm_request(text: str, twin, config: LLMConfig, client=None) -> RouteRequest:
    """Ask the LLM to read ``text``; return the validated request.

    Raises ProviderError when the endpoint fails or answers without a usable tool call, and
    NotUnderstood / InvalidQuery when its arguments do not validate.
    """
    import openai  # lazy: openai pulls httpx and pydantic (slow to import)

    client = client or make_client(config)
    tool = {"type": "function", "function": {"name": TOOL_NAME, "description": "Plan a route on the map.",
                                             "parameters": ROUTE_REQUEST_SCHEMA}}
    try:
        resp = client.chat.completions.create(
            model=config.model, temperature=0,
            messages=[{"role": "system", "content": instructions(twin)}, {"role": "user", "content": text}],
            tools=[tool], tool_choice={"type": "function", "function": {"name": TOOL_NAME}})
    except openai.OpenAIError as e:
        raise ProviderError(f"the LLM endpoint failed: {type(e).__name__}: {e}") from None
    try:
        call = resp.choices[0].message.tool_calls[0]
        if call.function.name != TOOL_NAME:
            raise ValueError(f"called tool '{call.function.name}'")
        args = json.loads(call.function.arguments)
    except (AttributeError, IndexError, TypeError, ValueError) as e:
        raise ProviderError(f"the LLM did not answer with a {TOOL_NAME} tool call ({e})") from None
    return request_from_tool_arguments(args, text, twin)


_NUMBER = re.compile(r"[-+]?\d+(?:\.\d+)?")


def _numbers_in(text: str) -> list[float]:
    return [float(v) for v in _NUMBER.findall(normalize(text).replace("\u2212", "-"))]


def _occurs(v: float, numbers: list[float]) -> bool:
    return any(math.isclose(abs(v), abs(n), rel_tol=1e-9, abs_tol=1e-6) for n in numbers)


def _mentions(text: str, lm) -> bool:
    """True when some run of words of ``text`` names landmark ``lm`` (the tolerant parser's matching)."""
    words = re.findall(r"[a-z0-9][a-z0-9'\-]*", normalize(text))
    longest = max(len(re.findall(r"\w+", n)) for n in [lm.name, *lm.aliases]) + 1
    for n in range(1, longest + 1):
        for i in range(len(words) - n + 1):
            if landmark_score(" ".join(words[i:i + n]), lm) >= 75:
                return True
    return False


def request_from_tool_arguments(args, text: str, twin) -> RouteRequest:
    """Validate the LLM's ``plan_route`` arguments against the user's ``text`` and the twin."""
    if not isinstance(args, dict):
        raise InvalidQuery("the LLM's tool arguments are not an object")
    unknown = set(args) - set(ROUTE_REQUEST_SCHEMA["properties"])
    if unknown:
        raise InvalidQuery(f"the LLM's tool arguments have unknown fields {sorted(unknown)}")
    if args.get("understood") is not True:
        raise NotUnderstood(f"the LLM did not understand the query: {args.get('missing') or 'no reason given'}")
    numbers = _numbers_in(text)
    points, names = {}, {}
    for role in ("start", "end"):
        p = args.get(role)
        if not isinstance(p, dict) or not p:
            raise NotUnderstood(f"the LLM gave no {role}")
        keys = set(p)
        if keys == {"landmark"}:
            lm = match_landmark(str(p["landmark"]), twin.landmarks)
            if lm is None:
                raise InvalidQuery(f"the LLM's {role} '{p['landmark']}' is not a landmark of this twin")
            if not _mentions(text, lm):
                raise InvalidQuery(f"the LLM's {role} '{lm.name}' is not named in the query")
            points[role], names[role] = (float(lm.cell_m[0]), float(lm.cell_m[1])), lm.name
        elif keys == {"x", "y"} or keys == {"lat", "lon"}:
            vals = [p[k] for k in sorted(keys)]
            if not all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in vals):
                raise InvalidQuery(f"the LLM's {role} coordinates are not numbers")
            for v in vals:
                if not _occurs(float(v), numbers):
                    raise InvalidQuery(f"the LLM's {role} coordinate {v} does not occur in the query")
            if keys == {"x", "y"}:
                points[role] = (float(p["x"]), float(p["y"]))
            else:
                x, y = twin.wgs84_to_local([float(p["lon"]), float(p["lat"])])
                points[role] = (float(x), float(y))
        else:
            raise InvalidQuery(f"the LLM's {role} must be a landmark, {{x, y}} or {{lat, lon}}, not {sorted(keys)}")
    threshold = args.get("threshold_dbm")
    if threshold is not None:
        if not isinstance(threshold, (int, float)) or not _occurs(float(threshold), numbers):
            raise InvalidQuery(f"the LLM's threshold {threshold} dBm does not occur in the query")
    detour = args.get("max_detour")
    if detour is not None:
        if not isinstance(detour, (int, float)) or not (_occurs(100.0 * detour, numbers) or _occurs(1.0 + detour, numbers)):
            raise InvalidQuery(f"the LLM's detour limit {detour} does not occur in the query")
    objective = args.get("objective") or ("coverage" if threshold is not None else "inverse-signal")
    return RouteRequest(start=points["start"], end=points["end"], objective=objective, threshold_dbm=threshold,
                        max_detour=detour, landmarks=names)


def phrase_answer(facts: str, config: LLMConfig, client=None) -> str | None:
    """Ask the LLM to rephrase the grounded answer ``facts``; None when it fails or changes a number.

    The rephrasing is accepted only if every number in it occurs in ``facts``.
    """
    import openai  # lazy: openai pulls httpx and pydantic (slow to import)

    try:
        client = client or make_client(config)
        resp = client.chat.completions.create(
            model=config.model, temperature=0,
            messages=[{"role": "system", "content": "Rephrase this route summary for a pedestrian in one or two "
                                                    "friendly sentences. Keep every number exactly; add no new ones."},
                      {"role": "user", "content": facts}])
        text = (resp.choices[0].message.content or "").strip()
    except (openai.OpenAIError, AttributeError, IndexError, ProviderError):
        return None
    if not text or not all(_occurs(v, _numbers_in(facts)) for v in _numbers_in(text)):
        return None
    return text
