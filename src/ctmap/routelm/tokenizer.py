"""A task tokenizer for route records: words as tokens, coordinates as tokens, no download.

The route language model reads and writes the chat records of :mod:`ctmap.semantic.dataset`. A
general-purpose sub-word tokenizer would cut ``(412, 87, -78.1)`` into a dozen pieces with no notion
of space; this tokenizer instead gives every cell coordinate its own token, and every step between
waypoints its own token, so the model's output layer *is* a distribution over the moves it can make:

* ``X<ix>`` for ``ix`` in ``0 .. nx-1`` and ``Y<iy>`` for ``iy`` in ``0 .. ny-1`` (cell indices, i.e.
  metres at 1 m cells);
* ``M<dx>,<dy>``: a *move*, the step from one waypoint to the next (``|dx|, |dy| <= max_step``,
  the dataset's waypoint spacing in cells). This is what the model predicts for each waypoint: one
  token, a choice among the ``(2 max_step + 1)^2`` steps, so its output is a local policy ("from
  here, towards there, step this way") rather than absolute coordinates it would have to compute;
* ``X<ix> Y<iy>`` after each move: the waypoint the move leads to, and ``DX<dx>``, ``DY<dy>``: the
  offset from that waypoint to the destination (``dx = xd - ix``). These four are *derived*, not
  predicted: pure functions of the query and the moves so far, inserted by the encoder in training
  (and excluded from the loss) and by every decoder at generation. They tell the model where it is
  and where the goal lies relative to it, which a small transformer would otherwise have to work
  out by adding up moves and subtracting coordinates;
* ``R<s>`` for the received power rounded to a whole dBm, ``s`` in ``rss_min .. rss_max``
  (clipped at the ends);
* one token per lower-cased word or punctuation mark of the system and user messages, the word list
  being built from the training records (unknown words become ``[UNK]``);
* special tokens: ``[PAD] [BOS] [EOS] [UNK]``, ``[SYS] [USR] [AST]`` opening each chat role, and
  ``[HDR_RSS] [HDR_XY]`` standing for the two route headers of the dataset's route text.

A record becomes ``[BOS] [SYS] words.. [USR] words/coords.. [AST] [HDR_*] X Y DX DY (R) {M X Y DX DY (R)}..
[EOS]`` (the first waypoint, the start, has no move); the system part is absent when the record has
no system message. The loss is taken on the moves, the ``R`` tokens and ``[EOS]``. :meth:`RouteTokenizer.decode_route`
turns the assistant tokens back into the dataset's route text with
:func:`ctmap.semantic.routetext.format_route_text`, so model output goes through the same parser and
harness as every other prediction.
"""

from __future__ import annotations

import json
import re
from collections import Counter
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..errors import InvalidInput, InvalidQuery
from ..semantic.routetext import ROUTE_HEADER_XY, format_route_text

SPECIAL = ["[PAD]", "[BOS]", "[EOS]", "[UNK]", "[SYS]", "[USR]", "[AST]", "[HDR_RSS]", "[HDR_XY]"]
RSS_MIN_DBM, RSS_MAX_DBM = -150, 0
#: coordinate span (cells) of a map-agnostic model's tokenizer (``Preset.agnostic``): it reads twins up to this size
AGNOSTIC_SPAN = 1024

# a coordinate group in a message: "(40, 60)" or "(40, 60, -78.1)"
_NUM = r"[-+]?\d+(?:\.\d+)?"
_COORD = re.compile(rf"[\(\[]\s*({_NUM})\s*,\s*({_NUM})(?:\s*,\s*({_NUM}))?\s*[\)\]]")
_WORD = re.compile(r"[a-z0-9][a-z0-9\-'.]*[a-z0-9]|[a-z0-9]|[^\sa-z0-9]")


@dataclass
class Waypoint:
    """One waypoint of a route: cell indices and, when the text carries it, the RSS in dBm."""

    ix: int
    iy: int
    rss_dbm: float | None = None


class RouteTokenizer:
    """Maps route records to token ids and back (see the module docstring for the layout).

    Parameters
    ----------
    nx, ny : grid size in cells; coordinate tokens cover ``0 .. nx-1`` and ``0 .. ny-1``.
    words : the word vocabulary (built by :meth:`build`).
    rss_min, rss_max : range of the RSS tokens in whole dBm.
    """

    def __init__(self, nx: int, ny: int, words: list[str], rss_min: int = RSS_MIN_DBM, rss_max: int = RSS_MAX_DBM,
                 max_step: int = 10):
        if nx < 1 or ny < 1:
            raise InvalidQuery(f"grid size must be positive, got nx={nx}, ny={ny}")
        if max_step < 1:
            raise InvalidQuery(f"max_step must be at least 1 cell, got {max_step}")
        self.nx, self.ny = int(nx), int(ny)
        self.rss_min, self.rss_max = int(rss_min), int(rss_max)
        self.max_step = int(max_step)
        r = range(-self.max_step, self.max_step + 1)
        self.moves = np.array([(dx, dy) for dy in r for dx in r], dtype=np.int64)  # move k -> (dx, dy)
        self.words = list(words)
        self.itos: list[str] = (list(SPECIAL) + [f"X{i}" for i in range(self.nx)] + [f"Y{i}" for i in range(self.ny)]
                                + [f"R{s}" for s in range(self.rss_min, self.rss_max + 1)]
                                + [f"DX{i}" for i in range(-self.nx + 1, self.nx)]
                                + [f"DY{i}" for i in range(-self.ny + 1, self.ny)]
                                + [f"M{dx},{dy}" for dx, dy in self.moves] + self.words)
        self.stoi = {t: i for i, t in enumerate(self.itos)}
        if len(self.stoi) != len(self.itos):
            raise InvalidQuery("duplicate tokens in the vocabulary")
        self.x0 = len(SPECIAL)
        self.y0 = self.x0 + self.nx
        self.r0 = self.y0 + self.ny
        self.dx0 = self.r0 + (self.rss_max - self.rss_min + 1)
        self.dy0 = self.dx0 + 2 * self.nx - 1
        self.m0 = self.dy0 + 2 * self.ny - 1
        self.w0 = self.m0 + len(self.moves)
        for t in SPECIAL:
            setattr(self, t.strip("[]").lower() + "_id", self.stoi[t])

    @property
    def derived_ranges(self) -> list[tuple[int, int]]:
        """Token-id ranges ``[lo, hi)`` the decoders write themselves (no loss in training): X, Y, DX, DY."""
        return [(self.x0, self.r0), (self.dx0, self.m0)]

    def waypoint_start(self, ids):
        """Where a waypoint's tokens begin in an answer's ``ids`` (an integer tensor or array): its
        ``X`` token (a waypoint reads ``X Y DX DY (R)``, then the move from it follows)."""
        return (ids >= self.x0) & (ids < self.y0)

    # ------------------------------------------------------------------ vocabulary
    @property
    def vocab_size(self) -> int:
        return len(self.itos)

    @classmethod
    def build(cls, records: list[dict], nx: int, ny: int, max_step: int = 10) -> "RouteTokenizer":
        """Build the word vocabulary from the system and user messages of ``records``."""
        counts: Counter = Counter()
        for rec in records:
            for msg in rec.get("messages", []):
                if msg.get("role") in ("system", "user"):
                    counts.update(t for kind, t in _split(msg.get("content", "")) if kind == "w")
        return cls(nx, ny, sorted(counts), max_step=max_step)

    def x_id(self, ix: int) -> int:
        """Token id of column ``ix`` (raises InvalidQuery outside the grid)."""
        if not 0 <= ix < self.nx:
            raise InvalidQuery(f"x = {ix} is outside the grid (0..{self.nx - 1})")
        return self.x0 + int(ix)

    def y_id(self, iy: int) -> int:
        """Token id of row ``iy`` (raises InvalidQuery outside the grid)."""
        if not 0 <= iy < self.ny:
            raise InvalidQuery(f"y = {iy} is outside the grid (0..{self.ny - 1})")
        return self.y0 + int(iy)

    def r_id(self, rss_dbm: float) -> int:
        """Token id of an RSS value (dBm, rounded to a whole dBm and clipped to the token range)."""
        s = int(np.clip(round(float(rss_dbm)), self.rss_min, self.rss_max))
        return self.r0 + s - self.rss_min

    def m_id(self, dx: int, dy: int) -> int:
        """Token id of the move ``(dx, dy)`` (raises InvalidQuery beyond ``max_step``)."""
        if max(abs(int(dx)), abs(int(dy))) > self.max_step:
            raise InvalidQuery(f"step ({dx}, {dy}) is longer than the tokenizer's max step of {self.max_step} cells")
        return self.m0 + (int(dy) + self.max_step) * (2 * self.max_step + 1) + int(dx) + self.max_step

    def move(self, tid: int) -> tuple[int, int]:
        """The ``(dx, dy)`` of a move token."""
        dx, dy = self.moves[tid - self.m0]
        return int(dx), int(dy)

    def waypoint_ids(self, ix: int, iy: int, end, rss_dbm: float | None = None, prev=None) -> list[int]:
        """Tokens of one waypoint: ``(M) X Y DX DY (R)``; the move from ``prev`` when given."""
        ids = [self.m_id(ix - prev[0], iy - prev[1])] if prev is not None else []
        ids += [self.x_id(ix), self.y_id(iy), *self.togo_ids(ix, iy, end)]
        return ids + ([self.r_id(rss_dbm)] if rss_dbm is not None else [])

    def togo_ids(self, ix: int, iy: int, end) -> list[int]:
        """The derived ``DX DY`` tokens: offset from waypoint ``(ix, iy)`` to the destination ``end``."""
        dx = min(max(int(end[0]) - int(ix), 1 - self.nx), self.nx - 1)
        dy = min(max(int(end[1]) - int(iy), 1 - self.ny), self.ny - 1)
        return [self.dx0 + dx + self.nx - 1, self.dy0 + dy + self.ny - 1]

    def kind(self, tid: int) -> str:
        """``"x"``, ``"y"``, ``"r"``, ``"dx"``, ``"dy"``, ``"m"`` (move), ``"w"`` (word) or ``"s"`` (special)."""
        for kind, hi in (("s", self.x0), ("x", self.y0), ("y", self.r0), ("r", self.dx0), ("dx", self.dy0),
                         ("dy", self.m0), ("m", self.w0)):
            if tid < hi:
                return kind
        return "w"

    def value(self, tid: int) -> int:
        """The number a coordinate or RSS token stands for."""
        k = self.kind(tid)
        if k == "x":
            return tid - self.x0
        if k == "y":
            return tid - self.y0
        if k == "r":
            return tid - self.r0 + self.rss_min
        if k == "dx":
            return tid - self.dx0 - self.nx + 1
        if k == "dy":
            return tid - self.dy0 - self.ny + 1
        raise ValueError(f"token {self.itos[tid]} carries no number")

    # ------------------------------------------------------------------ encoding
    def encode_text(self, text: str) -> list[int]:
        """Tokens of a system or user message: words, and ``X Y (R)`` for each coordinate group."""
        ids: list[int] = []
        for kind, val in _split(text):
            if kind == "w":
                ids.append(self.stoi.get(val, self.unk_id))
            else:
                ids.extend(self._coord_ids(val))
        return ids

    def _coord_ids(self, val) -> list[int]:
        x, y, r = val
        if not (0 <= x < self.nx and 0 <= y < self.ny):
            return [self.unk_id]
        ids = [self.x_id(x), self.y_id(y)]
        if r is not None:
            ids.append(self.r_id(r))
        return ids

    def encode_prompt(self, messages: list[dict], system: bool = True) -> list[int]:
        """Tokens of the prompt (system and user messages) up to and including ``[AST]``.

        ``system=False`` drops the system message (the system-prompt ablation at inference).
        """
        ids = [self.bos_id]
        for msg in messages:
            role = msg.get("role")
            if role == "system" and system:
                ids += [self.sys_id] + self.encode_text(msg.get("content", ""))
            elif role == "user":
                ids += [self.usr_id] + self.encode_text(msg.get("content", ""))
        return ids + [self.ast_id]

    def encode_answer(self, text: str, end) -> list[int]:
        """Tokens of an assistant route text: ``[HDR_*] X Y DX DY (R) {M X Y DX DY (R)} [EOS]``.

        ``end``: the destination cell. A step longer than ``max_step`` (Chebyshev) is an InvalidInput.
        """
        t = text.strip()
        ids = [self.hdr_xy_id if t.startswith(ROUTE_HEADER_XY) else self.hdr_rss_id]
        prev = None
        for kind, val in _split(t):
            if kind != "c":
                continue
            x, y, r = val
            if not (0 <= x < self.nx and 0 <= y < self.ny):
                raise InvalidInput(f"waypoint ({x}, {y}) is outside the {self.nx} x {self.ny} grid")
            if prev is not None and (x, y) == prev:
                continue
            if prev is not None and max(abs(x - prev[0]), abs(y - prev[1])) > self.max_step:
                raise InvalidInput(f"route step ({prev[0]}, {prev[1]}) -> ({x}, {y}) is longer than the model's "
                                   f"{self.max_step}-cell move; build the dataset with a waypoint spacing of at "
                                   f"most {self.max_step} cells")
            ids += self.waypoint_ids(x, y, end, r, prev)
            prev = (x, y)
        return ids + [self.eos_id]

    def origin(self, messages: list[dict]):
        """The start cell of a query: the first coordinate pair of the user message."""
        return self._query_pairs(messages)[0][:2]

    def destination(self, messages: list[dict]):
        """The destination cell of a query: the last coordinate pair of the user message."""
        return self._query_pairs(messages)[-1][:2]

    def _query_pairs(self, messages: list[dict]):
        user = next((m.get("content", "") for m in messages if m.get("role") == "user"), "")
        pairs = [v for kind, v in _split(user) if kind == "c"]
        if not pairs:
            raise InvalidInput("the user message holds no route coordinates")
        return pairs

    def encode_record(self, record: dict, system: bool = True) -> tuple[list[int], int]:
        """Tokens of a whole training record and the index where the answer starts.

        Returns ``(ids, n_prompt)``: the loss is taken on ``ids[n_prompt:]`` only.
        """
        msgs = record.get("messages")
        if not isinstance(msgs, list):
            raise InvalidInput(f"record {record.get('id')!r} has no 'messages' list")
        answer = next((m.get("content", "") for m in msgs if m.get("role") == "assistant"), None)
        if answer is None:
            raise InvalidInput(f"record {record.get('id')!r} has no assistant message to train on")
        prompt = self.encode_prompt(msgs, system=system)
        return prompt + self.encode_answer(answer, self.destination(msgs)), len(prompt)

    # ------------------------------------------------------------------ decoding
    def waypoints(self, ids: list[int]) -> list[Waypoint]:
        """Read waypoints from generated answer tokens: each ``X`` followed by ``Y`` (and ``R``).

        Moves and the derived ``DX DY`` tokens are skipped (the ``X Y`` after a move are its end).
        Malformed groups (an ``X`` without its ``Y``, a stray ``Y`` or ``R``) are dropped, exactly
        as the harness's lenient parser would drop unreadable text; ``[EOS]`` ends the answer.
        """
        out: list[Waypoint] = []
        ids = [t for t in ids if self.kind(t) not in ("dx", "dy", "m")]
        i = 0
        while i < len(ids):
            t = ids[i]
            if t == self.eos_id:
                break
            if self.kind(t) == "x" and i + 1 < len(ids) and self.kind(ids[i + 1]) == "y":
                wp = Waypoint(self.value(t), self.value(ids[i + 1]))
                i += 2
                if i < len(ids) and self.kind(ids[i]) == "r":
                    wp.rss_dbm = float(self.value(ids[i]))
                    i += 1
                out.append(wp)
                continue
            i += 1
        return out

    def decode_route(self, ids: list[int], with_rss: bool | None = None) -> str:
        """The route text of generated answer tokens (dataset format), ``"Route (x, y): "`` when empty.

        ``with_rss`` defaults to the header the model produced (``[HDR_RSS]`` or ``[HDR_XY]``); waypoints
        without an RSS token then get none and the RSS-free form is written.
        """
        wps = self.waypoints(ids)
        if with_rss is None:
            with_rss = bool(ids) and ids[0] == self.hdr_rss_id
        pts = np.array([[w.ix, w.iy] for w in wps], dtype=np.int64).reshape(-1, 2)
        if with_rss and wps and all(w.rss_dbm is not None for w in wps):
            return format_route_text(pts, [w.rss_dbm for w in wps])
        return format_route_text(pts)

    # ------------------------------------------------------------------ storage
    def to_dict(self) -> dict:
        return {"kind": "ctmap-route-tokenizer", "version": 2, "nx": self.nx, "ny": self.ny,
                "rss_min": self.rss_min, "rss_max": self.rss_max, "max_step": self.max_step, "words": self.words}

    def save(self, path) -> None:
        Path(path).write_text(json.dumps(self.to_dict(), indent=1))

    @classmethod
    def load(cls, path) -> "RouteTokenizer":
        try:
            d = json.loads(Path(path).read_text())
        except (OSError, ValueError) as e:
            raise InvalidInput(f"cannot read the route tokenizer {path}: {e}") from e
        if d.get("kind") != "ctmap-route-tokenizer":
            raise InvalidInput(f"{path} is not a CTMap route tokenizer")
        if d.get("version") != 2:
            raise InvalidInput(f"{path} is a route tokenizer of version {d.get('version')} (this CTMap reads "
                               "version 2, with move tokens): train the model again with `ctmap train`")
        return cls(d["nx"], d["ny"], d["words"], d["rss_min"], d["rss_max"], d["max_step"])


def _split(text: str):
    """Split a message into ``("c", (x, y, rss|None))`` coordinate groups and ``("w", word)`` tokens."""
    pos = 0
    for m in _COORD.finditer(text):
        yield from (("w", w) for w in _WORD.findall(text[pos:m.start()].lower()))
        x, y, r = m.group(1), m.group(2), m.group(3)
        yield "c", (int(np.floor(float(x))), int(np.floor(float(y))), None if r is None else float(r))
        pos = m.end()
    yield from (("w", w) for w in _WORD.findall(text[pos:].lower()))
