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
import stat
import tempfile

import numpy as np

from .errors import FileFormatError, ParameterTypeError, ValidationError

__all__ = ["atomic_write", "target_path", "save_archive", "load_archive", "write_json"]


def target_path(path, owner: str, name: str = "path") -> str:
    """``path`` as a string, or a :class:`~ctxfilter.ParameterTypeError` naming the parameter."""
    if isinstance(path, (str, os.PathLike)):
        path = os.fspath(path)
        if isinstance(path, str) and path:
            return path
    raise ParameterTypeError(f"The {name!r} parameter of {owner} must be a file path (str or os.PathLike); "
                             f"got {path!r} ({type(path).__name__}).")


def atomic_write(path, write, suffix: str = "", *, owner: str = "save", name: str = "path") -> None:
    """Call ``write(tmp_path)`` on a temporary file beside ``path``, fsync it, rename it over ``path``.

    ``path`` may be a symbolic link: the file it points to is replaced and the link kept.  An
    existing file keeps its permission bits; a read-only one (no owner write bit) is refused
    rather than silently made writable.  A missing or unwritable folder is reported with the
    target's name, never the temporary file's.
    """
    given = target_path(path, owner, name)
    path = os.path.realpath(given)            # through symlinks: replace the target, keep the link
    folder = os.path.dirname(path)
    shown = given if given == path else f"{given} (-> {path})"
    if not os.path.isdir(folder):
        raise ValidationError(f"The {name!r} parameter of {owner} must be in an existing folder; got {shown!r}, "
                              f"whose folder {folder!r} does not exist.")
    if os.path.isdir(path):
        raise ValidationError(f"The {name!r} parameter of {owner} must name a file; got the folder {shown!r}.")
    mode = None
    if os.path.exists(path):
        mode = stat.S_IMODE(os.stat(path).st_mode)
        if not mode & stat.S_IWUSR:
            raise ValidationError(f"The {name!r} parameter of {owner} names a read-only file ({shown!r}, mode "
                                  f"{mode:o}); refusing to replace it. Make it writable or save elsewhere.")
    try:
        fd, tmp = tempfile.mkstemp(prefix=".tmp-", suffix=suffix, dir=folder)
    except OSError as exc:
        raise ValidationError(f"The {name!r} parameter of {owner} must be in a writable folder; cannot write "
                              f"{shown!r} ({exc.strerror or exc}).") from None
    os.close(fd)
    if mode is None:
        umask = os.umask(0)
        os.umask(umask)
        mode = 0o666 & ~umask         # mkstemp makes 0600; a new saved file gets the usual mode
    os.chmod(tmp, mode)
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


def save_archive(path, format_name: str, version: int, arrays: dict, *, owner: str = "save", **meta) -> None:
    """Write ``arrays`` and the JSON-serialisable ``meta`` as a checked archive (atomic)."""
    arrays = {k: np.array(v, order="C") for k, v in arrays.items()}
    names = sorted(arrays)
    head = {"format": format_name, "version": version, **meta, "arrays": names}
    head["sha256"] = _digest(arrays, names, head)
    arrays["__meta__"] = np.frombuffer(json.dumps(head, sort_keys=True).encode("utf-8"), dtype=np.uint8)

    def write(tmp):
        with open(tmp, "wb") as fh:
            np.savez_compressed(fh, **arrays)

    atomic_write(path, write, ".npz", owner=owner)


def load_archive(path, format_name: str, version: int, *, owner: str = "load") -> tuple[dict, dict]:
    """Read and check an archive written by :func:`save_archive`; returns ``(arrays, meta)``.

    A missing or unreadable file raises the usual ``OSError`` (``FileNotFoundError``...);
    anything wrong *inside* the file — whatever the zip or ``.npy`` reader trips over
    (bad CRC, "encrypted" or unknown-compression flags from a flipped bit, a header
    asking for an impossible array) — is a :class:`~ctxfilter.FileFormatError`.
    """
    path = target_path(path, owner)
    with open(path, "rb") as fh:        # OSError (missing, a folder, no permission) passes through
        head = fh.read(4)
        fh.seek(0)
        if head[:2] != b"PK":                # every .npz is a zip archive
            what = "empty" if not head else f"it starts with {head!r}, not a zip archive's b'PK'"
            raise FileFormatError(f"{path}: not a ctxfilter file ({what}; ctxfilter saves .npz archives).")
        try:
            npz = np.load(fh, allow_pickle=False)
            if not isinstance(npz, np.lib.npyio.NpzFile):
                raise ValueError("a single array, not an archive")
            with npz:
                arrays = {name: npz[name] for name in npz.files}
        except Exception as exc:     # noqa: BLE001 - every failure of the readers means a damaged file
            raise FileFormatError(f"{path}: not a readable ctxfilter file (damaged or truncated?): "
                                  f"{type(exc).__name__}: {exc}") from exc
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


def write_json(obj, path, *, owner: str = "write_json") -> None:
    """Atomic JSON write (the folder is created if missing)."""
    folder = os.path.dirname(os.path.realpath(target_path(path, owner)))
    os.makedirs(folder, exist_ok=True)

    def write(tmp):
        with open(tmp, "w", encoding="utf-8") as fh:
            json.dump(obj, fh, indent=1)

    atomic_write(path, write, ".json", owner=owner)
