"""Saved files (private): atomic writes and checked ``.npz`` archives that load without pickle.

An archive is a NumPy ``.npz`` (a zip of ``.npy`` arrays) read with ``allow_pickle=False``,
plus a ``__meta__`` entry: UTF-8 JSON as a ``uint8`` array holding the format name and
version, the list of arrays and a SHA-256 digest over the metadata itself (canonical
JSON) and every array's name, dtype, shape and bytes.  A truncated, edited, foreign or newer-format file raises
:class:`~ctxfilter.FileFormatError`.  Every write goes to a temporary file in the target's
folder, is flushed to disk and renamed over the target, so a crash never leaves a
half-written file under the target name.
"""

from __future__ import annotations

import hashlib
import json
import os
import tempfile
import zipfile
import zlib

import numpy as np

from .errors import FileFormatError

__all__ = ["atomic_write", "save_archive", "load_archive", "write_json"]


def atomic_write(path, write, suffix: str = "") -> None:
    """Call ``write(tmp_path)`` on a temporary file beside ``path``, fsync it, rename it over ``path``."""
    path = os.fspath(path)
    folder = os.path.dirname(os.path.abspath(path))
    fd, tmp = tempfile.mkstemp(prefix=".tmp-", suffix=suffix, dir=folder)
    os.close(fd)
    umask = os.umask(0)
    os.umask(umask)
    os.chmod(tmp, 0o666 & ~umask)     # mkstemp makes 0600; a saved file gets the usual mode
    try:
        write(tmp)
        with open(tmp, "rb+") as fh:
            os.fsync(fh.fileno())
        os.replace(tmp, path)
    except BaseException:
        try:
            os.unlink(tmp)
        except FileNotFoundError:
            pass
        raise


def _digest(arrays: dict, names, meta: dict | None = None) -> str:
    """SHA-256 over every array's name, dtype, shape and bytes, and the metadata's canonical JSON."""
    h = hashlib.sha256()
    if meta is not None:
        h.update(json.dumps({k: v for k, v in meta.items() if k != "sha256"}, sort_keys=True).encode("utf-8"))
    for name in names:
        a = np.array(arrays[name], order="C")
        h.update(name.encode())
        h.update(str(a.dtype.str).encode())
        h.update(str(a.shape).encode())
        h.update(a.tobytes())
    return h.hexdigest()


def save_archive(path, format_name: str, version: int, arrays: dict, **meta) -> None:
    """Write ``arrays`` and the JSON-serialisable ``meta`` as a checked archive (atomic)."""
    arrays = {k: np.array(v, order="C") for k, v in arrays.items()}
    names = sorted(arrays)
    head = {"format": format_name, "version": version, **meta, "arrays": names}
    head["sha256"] = _digest(arrays, names, head)
    arrays["__meta__"] = np.frombuffer(json.dumps(head, sort_keys=True).encode("utf-8"), dtype=np.uint8)

    def write(tmp):
        with open(tmp, "wb") as fh:
            np.savez_compressed(fh, **arrays)

    atomic_write(path, write, ".npz")


def load_archive(path, format_name: str, version: int) -> tuple[dict, dict]:
    """Read and check an archive written by :func:`save_archive`; returns ``(arrays, meta)``."""
    path = os.fspath(path)
    try:
        with open(path, "rb") as fh:
            npz = np.load(fh, allow_pickle=False)
            if not isinstance(npz, np.lib.npyio.NpzFile):
                raise ValueError("a single array, not an archive")
            with npz:
                arrays = {name: npz[name] for name in npz.files}
    except FileNotFoundError:
        raise
    except (zipfile.BadZipFile, zlib.error, ValueError, OSError, EOFError, KeyError) as exc:
        raise FileFormatError(f"{path}: not a readable ctxfilter file (damaged or truncated?): {exc}") from exc
    if "__meta__" not in arrays:
        raise FileFormatError(f"{path}: no '__meta__' entry; not a ctxfilter file.")
    try:
        meta = json.loads(arrays.pop("__meta__").tobytes().decode("utf-8"))
    except (UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise FileFormatError(f"{path}: the metadata is damaged: {exc}") from exc
    if not isinstance(meta, dict) or meta.get("format") != format_name:
        got = meta.get("format") if isinstance(meta, dict) else None
        raise FileFormatError(f"{path}: expected a {format_name!r} file; got format {got!r}.")
    ver = meta.get("version")
    if not isinstance(ver, int):
        raise FileFormatError(f"{path}: the format version is missing or not an integer.")
    if ver > version:
        raise FileFormatError(f"{path}: written in format version {ver}, newer than this ctxfilter reads ({version}); "
                              "upgrade ctxfilter.")
    names = meta.get("arrays")
    if not isinstance(names, list) or sorted(arrays) != sorted(names):
        raise FileFormatError(f"{path}: the archive's arrays do not match its metadata (edited or damaged).")
    if _digest(arrays, sorted(names), meta) != meta.get("sha256"):
        raise FileFormatError(f"{path}: checksum mismatch: the file was edited or damaged.")
    return arrays, meta


def write_json(obj, path) -> None:
    """Atomic JSON write."""
    folder = os.path.dirname(os.path.abspath(os.fspath(path)))
    os.makedirs(folder, exist_ok=True)

    def write(tmp):
        with open(tmp, "w", encoding="utf-8") as fh:
            json.dump(obj, fh, indent=1)

    atomic_write(path, write, ".json")
