"""Files in and out: the one atomic writer of a single output file (:func:`write_atomic`), the
one reader of JSON-lines files (:func:`read_jsonl`, datasets and predictions) and the crash-test hook
(:func:`crash_point`)."""

from __future__ import annotations

import json
import os
import tempfile
import time
from pathlib import Path
from typing import Callable

from .errors import InvalidInput


PAUSE_ENV = "CTMAP_TEST_PAUSE_AT"  # crash tests: the point to stop at, e.g. "atomic:filled" or "atomic:filled#2"
PAUSE_FILE_ENV = "CTMAP_TEST_PAUSE_FILE"  # crash tests: the marker file written when the point is reached
_passed: dict[str, int] = {}


def crash_point(name: str) -> None:
    """A documented hook for crash tests; does nothing unless ``CTMAP_TEST_PAUSE_AT`` names this point.

    When the environment variable ``CTMAP_TEST_PAUSE_AT`` is ``name`` (or ``name#k``: the k-th time
    this process reaches it), the process writes the point's name into the file named by
    ``CTMAP_TEST_PAUSE_FILE`` and then sleeps until it is killed, so that a test can ``kill -9`` it at
    exactly that point of a write. The points: ``atomic:start`` (nothing written yet), ``atomic:partial``
    (a twin's arrays written, its manifest not), ``atomic:filled`` (the new content complete in its
    temporary directory), ``atomic:swapped`` (the new content exchanged into place, the old
    one at the temporary name; with two renames: the old content moved aside, the new one not yet in
    place), ``atomic:done`` (the new content in place, the old one not yet removed), and
    ``file:filled`` / ``file:done`` around the rename of :func:`write_atomic`.
    """
    want = os.environ.get(PAUSE_ENV)
    if not want:
        return
    point, _, nth = want.partition("#")
    if point != name:
        return
    _passed[name] = _passed.get(name, 0) + 1
    if _passed[name] != (int(nth) if nth.isdigit() else 1):
        return
    marker = os.environ.get(PAUSE_FILE_ENV)
    if marker:
        Path(marker).write_text(want)
    while True:  # until killed
        time.sleep(60)


def write_atomic(path, content) -> Path:
    """Write ``content`` to ``path`` through a temporary sibling and a rename.

    ``content`` is a ``str``, ``bytes``, or a callable that writes the file at the ``Path`` it is
    given (for example ``lambda p: fig.savefig(p, format="png")``). A failure or an interrupt leaves
    whatever was at ``path`` before untouched and removes the temporary file: never a half-written
    output. Parent directories are created; the file gets the usual permissions (0666 less the umask).
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=path.suffix, dir=path.parent)
    os.close(fd)
    tmp = Path(tmp)
    umask = os.umask(0)
    os.umask(umask)
    os.chmod(tmp, 0o666 & ~umask)  # mkstemp makes 0600; give the file the usual permissions
    try:
        if callable(content):
            content(tmp)
        elif isinstance(content, bytes):
            tmp.write_bytes(content)
        else:
            tmp.write_text(content)
        crash_point("file:filled")
        os.replace(tmp, path)
        crash_point("file:done")
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise
    return path


def read_jsonl(path, check: Callable[[dict], str | None] | None = None) -> list[dict]:
    """Read a JSON-lines file into a list of objects, one per non-blank line, in file order.

    ``check`` (optional) is asked about every object and returns ``None`` when it is fine, else what
    is wrong with it (for example ``"is not a chat record (no 'messages' list)"``). A missing file,
    a line that is not JSON, a line that is not a JSON object, or one ``check`` refuses raises
    :class:`ctmap.errors.InvalidInput` naming the file and the line (``path:line ...``).
    """
    p = Path(path)
    if not p.is_file():
        raise InvalidInput(f"'{p}' does not exist or is not a file")
    out = []
    with open(p, encoding="utf-8") as f:
        for n, line in enumerate(f, 1):
            if not line.strip():
                continue
            try:
                obj = json.loads(line)
            except json.JSONDecodeError as e:
                raise InvalidInput(f"{p}:{n} is not valid JSON ({e.msg})") from None
            if not isinstance(obj, dict):
                raise InvalidInput(f"{p}:{n} is not a JSON object")
            if check is not None and (problem := check(obj)) is not None:
                raise InvalidInput(f"{p}:{n} {problem}")
            out.append(obj)
    return out
