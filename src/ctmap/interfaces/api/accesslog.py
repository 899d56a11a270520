"""The JSON-lines access log: one line per request, appended with one ``write`` (so several worker
processes can share one file), with the request id, the route, the status, the latency and the twin
version the answer was computed on. Never a header, a body or a query string: no token reaches it.

Fields: ``time`` (UTC, ISO 8601), ``request_id`` (also the ``X-Request-ID`` header of the answer),
``worker`` (process id), ``client`` (address), ``method``, ``route`` (the endpoint's path template,
e.g. ``/api/route``; the raw path for a URL that matches none), ``status``, ``latency_ms``,
``twin_version``.
"""

from __future__ import annotations

import json
import os
import sys
from datetime import datetime, timezone
from pathlib import Path


class AccessLog:
    """Append JSON lines to ``path`` (``"-"``: standard error)."""

    def __init__(self, path: str | Path):
        self.path = str(path)
        if self.path == "-":
            self._fd = sys.stderr.fileno()
        else:
            Path(self.path).parent.mkdir(parents=True, exist_ok=True)
            self._fd = os.open(self.path, os.O_WRONLY | os.O_APPEND | os.O_CREAT, 0o644)

    def write(self, **fields) -> None:
        rec = {"time": datetime.now(timezone.utc).isoformat(timespec="milliseconds"), **fields}
        os.write(self._fd, (json.dumps(rec, separators=(",", ":")) + "\n").encode())

    def close(self) -> None:
        if self.path != "-":
            os.close(self._fd)
