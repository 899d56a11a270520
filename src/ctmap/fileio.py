"""Atomic file writes: the one way CTMap writes a single output file."""

from __future__ import annotations

import os
import tempfile
from pathlib import Path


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
        os.replace(tmp, path)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise
    return path
