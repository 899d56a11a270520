"""Twin directories: atomic save, validated load.

Layout of a twin directory::

    twin.json            manifest (format version, provenance, CRS, grid, BS, settings, timings, ...)
    arrays/<name>.npy    walkable [ny, nx] bool, extra layers; path gain per BS as windows
                         (:mod:`ctmap.twin.stack`): path_gain_windows.npy [n_bs, 4] int64 (iy0, ix0,
                         wy, wx) and path_gain_data.npy (the windows' float32 values, flat, in
                         order); twins written before windows have a dense path_gain.npy
    landmarks.json       named places
    scene/               generated Mitsuba scene (XML + PLY meshes), when built from footprints
    figures/             PNG figures written with every build

Writes are atomic: everything is written into a sibling temporary directory, which then replaces
the target in one step (Linux ``renameat2`` exchange; elsewhere two renames), so a build killed
half-way leaves any previous twin loadable. The
temporary names carry the writer's process id (``.<name>.tmp-<pid>-*``, ``.<name>.old-<pid>``): the
next write removes those of processes that are gone (a reader ignores them), and a read first puts
back a previous twin left aside by a write killed between its two renames (:func:`recover`).
Processes that share a twin directory (the API's workers) coordinate through :func:`twin_lock`
(``fcntl`` locks on ``.<name>.lock`` beside it): writers exclusively, readers of a newer version shared.
The crash tests stop a write at the points of :func:`ctmap.fileio.crash_point`.

This module owns the files, not the object: it writes any twin-like object (:func:`save_twin` reads
only its attributes) and reads a directory's manifest and arrays with clear errors
(:func:`read_manifest`, :func:`read_arrays`, :func:`read_landmarks`, :func:`check_grid`,
:func:`corrupt_as_invalid`); :meth:`ctmap.twin.model.Twin.load` builds the Twin from them. It never
imports :mod:`ctmap.twin.model`.
"""

from __future__ import annotations

import contextlib
import ctypes
import fcntl
import json
import os
import re
import shutil
import tempfile
from pathlib import Path

import numpy as np

from ..errors import InvalidTwin
from ..fileio import crash_point
from ..jsonutil import json_default
from .stack import LayerStack

FORMAT_VERSION = 1
MANIFEST = "twin.json"


def manifest_json(manifest: dict) -> str:
    """The text of ``twin.json`` for ``manifest`` (indented, NumPy values as plain JSON)."""
    return json.dumps(manifest, indent=2, sort_keys=False, default=json_default)


def write_twin_files(twin, directory: Path) -> None:
    """Write the twin's manifest and arrays into an existing, empty ``directory``."""
    arrays = directory / "arrays"
    arrays.mkdir(parents=True, exist_ok=True)
    pg = twin.path_gain
    table, flat = (pg if isinstance(pg, LayerStack) else LayerStack.from_dense(pg)).to_flat()
    np.save(arrays / "path_gain_windows.npy", table)
    np.save(arrays / "path_gain_data.npy", flat)
    np.save(arrays / "walkable.npy", twin.walkable.astype(bool))
    for name, arr in twin.extra_arrays.items():
        np.save(arrays / f"{name}.npy", arr)
    crash_point("atomic:partial")
    (directory / "landmarks.json").write_text(json.dumps([lm.to_dict() for lm in twin.landmarks], indent=1))
    gj = getattr(twin, "_buildings_geojson", None)  # footprints (obstacles live in the manifest)
    src = Path(twin.path) / "buildings.geojson" if twin.path is not None else None
    if gj is not None:
        (directory / "buildings.geojson").write_text(json.dumps(gj))
    elif src is not None and src.is_file() and src.resolve() != (directory / "buildings.geojson").resolve():
        shutil.copy2(src, directory / "buildings.geojson")
    m = dict(twin.manifest)
    m["format_version"] = FORMAT_VERSION
    m["grid"] = {"nx": twin.nx, "ny": twin.ny, "cell_size_m": twin.cell_size}
    m["frequency_hz"] = twin.frequency_hz
    m["base_stations"] = [bs.to_dict() for bs in twin.base_stations]
    m["arrays"] = sorted(["path_gain", "walkable", *twin.extra_arrays])
    m["walkable_fraction"] = twin.walkable_fraction
    m["coverage_fraction"] = twin.coverage_fraction
    (directory / MANIFEST).write_text(manifest_json(m))


def atomic_directory(target: Path, fill) -> Path:
    """Create ``target`` atomically: ``fill(tmpdir)`` writes the content, then it replaces target.

    Whatever was at ``target`` stays intact until the new content is complete; if ``fill`` raises
    (or the process dies) the temporary directory is removed (or left as ``.<name>.tmp-*``, ignored).
    """
    target = Path(target).resolve()
    target.parent.mkdir(parents=True, exist_ok=True)
    recover(target)  # a previous write killed between its renames: its old content first
    remove_stale(target)
    crash_point("atomic:start")
    tmp = Path(tempfile.mkdtemp(prefix=f".{target.name}.tmp-{os.getpid()}-", dir=target.parent))
    try:
        fill(tmp)
        crash_point("atomic:filled")
        if target.exists() and _exchange(tmp, target):  # one atomic step: new in place, old at tmp
            crash_point("atomic:swapped")
            crash_point("atomic:done")
            shutil.rmtree(tmp, ignore_errors=True)
            return target
        old = None
        if target.exists():  # no renameat2 here: two renames (recover() finishes an interrupted pair)
            old = target.parent / f".{target.name}.old-{os.getpid()}"
            if old.exists():
                shutil.rmtree(old)
            os.rename(target, old)
            crash_point("atomic:swapped")
        os.rename(tmp, target)
        crash_point("atomic:done")
        if old is not None:
            shutil.rmtree(old, ignore_errors=True)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    return target


_RENAME_EXCHANGE = 2  # renameat2 flag (Linux >= 3.15)
_AT_FDCWD = -100


def _exchange(a: Path, b: Path) -> bool:
    """Swap two directories atomically (Linux ``renameat2(RENAME_EXCHANGE)``): no moment without
    ``b``. False where the call is not available (then the caller renames twice)."""
    if os.environ.get("CTMAP_NO_RENAME_EXCHANGE"):  # tests of the two-rename path
        return False
    try:
        fn = ctypes.CDLL(None, use_errno=True).renameat2
    except (OSError, AttributeError):
        return False
    return fn(_AT_FDCWD, os.fsencode(str(a)), _AT_FDCWD, os.fsencode(str(b)), _RENAME_EXCHANGE) == 0


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True


def remove_stale(target: Path) -> list[Path]:
    """Remove the leftovers of writes to ``target`` by processes that are gone (killed mid-write):
    ``.<name>.tmp-<pid>-*`` always, ``.<name>.old-<pid>`` once ``target`` is in place. Returns them."""
    target = Path(target)
    pat = re.compile(rf"^\.{re.escape(target.name)}\.(tmp|old)-(\d+)(-.*)?$")
    gone = []
    if not target.parent.is_dir():
        return gone
    for p in target.parent.iterdir():
        m = pat.match(p.name)
        if not m or int(m.group(2)) == os.getpid() or _alive(int(m.group(2))):
            continue
        if m.group(1) == "old" and not target.exists():
            continue  # the only complete copy: recover() puts it back
        shutil.rmtree(p, ignore_errors=True)
        gone.append(p)
    return gone


@contextlib.contextmanager
def twin_lock(path, *, exclusive: bool = True):
    """Hold an ``fcntl`` lock on ``.<name>.lock`` beside twin directory ``path`` for the block:
    exclusive for a process that writes a new version, shared for one that reads a version another
    process wrote (so that it never reads between a writer's two renames)."""
    path = Path(path).resolve()
    lock = path.parent / f".{path.name}.lock"
    fd = os.open(lock, os.O_RDWR | os.O_CREAT, 0o666)
    try:
        fcntl.flock(fd, fcntl.LOCK_EX if exclusive else fcntl.LOCK_SH)
        yield
    finally:
        os.close(fd)  # closing releases the lock


def _link_or_copy(src, dst):
    """Hard-link ``src`` to ``dst`` (same file system), else copy it."""
    try:
        os.link(src, dst)
    except OSError:
        shutil.copy2(src, dst)
    return dst


def save_twin(twin, path, extra_files=None) -> Path:
    """Save ``twin`` to directory ``path`` atomically. ``extra_files(tmpdir)`` may add files."""

    def fill(tmp: Path):
        # keep generated scene / figures of a previous save of the same twin when not rewritten
        src = twin.path
        if src is not None and Path(src).exists() and Path(src).resolve() != tmp:
            for sub in ("scene", "figures", "versions"):
                if (Path(src) / sub).exists():
                    # scene meshes and version records are never rewritten in place: hard links make
                    # an update O(1) in the history's size; figures are redrawn, so they are copied
                    fn = shutil.copy2 if sub == "figures" else _link_or_copy
                    shutil.copytree(Path(src) / sub, tmp / sub, dirs_exist_ok=True, copy_function=fn)
        write_twin_files(twin, tmp)
        if extra_files is not None:
            extra_files(tmp)

    out = atomic_directory(Path(path), fill)
    twin.path = out
    return out


def recover(path: Path) -> bool:
    """Finish a replacement interrupted between its two renames (target moved aside, new one not
    yet in place): move the complete previous twin ``.<name>.old-*`` back. True when recovered."""
    path = Path(path)
    if path.exists() or not path.parent.is_dir():
        return False
    olds = sorted(path.parent.glob(f".{path.name}.old-*"), key=lambda p: p.stat().st_mtime, reverse=True)
    for old in olds:
        if (old / MANIFEST).is_file():
            try:
                os.rename(old, path)
                return True
            except OSError:
                return False
    return False


def read_manifest(path) -> dict:
    """The manifest of twin directory ``path`` (after :func:`recover`); :class:`InvalidTwin` with a
    clear message when the directory is missing, is not a twin, is corrupt or is too new."""
    path = Path(path)
    recover(path)
    if not path.exists():
        raise InvalidTwin(f"twin directory '{path}' does not exist; build one with 'ctmap twin build --out {path}'")
    mf = path / MANIFEST
    if not mf.is_file():
        raise InvalidTwin(f"'{path}' is not a twin directory (no {MANIFEST}); build one with 'ctmap twin build --out DIR'")
    try:
        m = json.loads(mf.read_text())
    except (json.JSONDecodeError, UnicodeDecodeError) as e:
        raise InvalidTwin(f"{mf} is corrupt ({e}); rebuild the twin with 'ctmap twin build'") from None
    if not isinstance(m, dict) or "format_version" not in m:
        raise InvalidTwin(f"{mf} is not a CTMap manifest (no format_version); rebuild the twin")
    fv = m["format_version"]
    if not isinstance(fv, int) or fv > FORMAT_VERSION:
        raise InvalidTwin(
            f"twin format version {fv} is newer than this CTMap understands ({FORMAT_VERSION}); upgrade ctmap"
        )
    return m


@contextlib.contextmanager
def corrupt_as_invalid(path):
    """Turn a read or parse failure inside the block into :class:`InvalidTwin` ("corrupt or incomplete")."""
    try:
        yield
    except InvalidTwin:
        raise
    except (OSError, ValueError, KeyError, TypeError, EOFError) as e:
        raise InvalidTwin(f"twin '{path}' is corrupt or incomplete ({type(e).__name__}: {e}); rebuild it") from None


def read_arrays(path, manifest: dict) -> tuple[np.ndarray, np.ndarray, dict[str, np.ndarray]]:
    """``(path_gain, walkable, extra_arrays)`` of twin directory ``path`` (no pickles)."""
    path = Path(path)
    wk = np.load(path / "arrays" / "walkable.npy", allow_pickle=False)
    if (path / "arrays" / "path_gain_windows.npy").is_file():
        n, g = len(manifest.get("base_stations", [])), manifest["grid"]
        pg = LayerStack.from_flat((n, g["ny"], g["nx"]), np.load(path / "arrays" / "path_gain_windows.npy", allow_pickle=False),
                                  np.load(path / "arrays" / "path_gain_data.npy", allow_pickle=False))
    else:  # written before windows: one dense [n_bs, ny, nx] array
        pg = LayerStack.from_dense(np.load(path / "arrays" / "path_gain.npy", allow_pickle=False))
    extra = {}
    for name in manifest.get("arrays", []):
        if name not in ("path_gain", "walkable"):
            extra[name] = np.load(path / "arrays" / f"{name}.npy", allow_pickle=False)
    return pg, wk, extra


def read_landmarks(path) -> list[dict]:
    """The landmark records of ``landmarks.json`` (none when the file is absent)."""
    p = Path(path) / "landmarks.json"
    return json.loads(p.read_text()) if p.exists() else []


def check_grid(path, manifest: dict, path_gain: np.ndarray, walkable: np.ndarray, n_bs: int) -> None:
    """Refuse arrays whose shapes differ from the manifest's grid and base stations."""
    g = manifest["grid"]
    if path_gain.shape != (n_bs, g["ny"], g["nx"]) or walkable.shape != (g["ny"], g["nx"]):
        raise InvalidTwin(
            f"arrays in '{path}' do not match the manifest grid ({path_gain.shape} vs {g}); rebuild the twin"
        )
