"""Versioned, atomic, checked save / load of fitted estimators: one ``.npz`` with a JSON header.

The file is an uncompressed ``.npz`` (a zip of ``.npy`` arrays). Its ``__header__`` member is a JSON
object ``{kind, format_version, hioc_version, params, extra, checksum}``: the estimator class, the
file-format version, the hyperparameters, whatever else the estimator keeps (the optimisation
history, ...), and a SHA-256 over the rest of the header and every array (name, dtype, shape,
bytes), so a file that was cut short or altered is refused rather than loaded wrong.

Saving is atomic: the archive is written to a temporary file beside the target, flushed and
fsync'ed, then renamed over the target with :func:`os.replace`. A save that fails or is killed at
any moment leaves the old file (or no file) in place, never a partial one; at worst a hidden
``.<name>.<host>-<pid>.*.tmp`` file stays beside it, and the next successful save of the same
target deletes it (once no process of that id runs on this host; a temporary of another host, or
of an older hioc that did not name its process, once it is a day old).

Loading reads the whole file, checks its structure, its header and the checksum, and raises
:class:`hioc.errors.ModelFileError` for every file that is not an intact hioc model (empty,
truncated, a ``.npy``, a foreign zip, a header of the wrong shape); path problems (a missing file, a
directory, an empty name) raise :class:`hioc.errors.InvalidParameterError` naming the path.
"""

from __future__ import annotations

import contextlib
import hashlib
import io
import json
import numbers
import os
import re
import socket
import tempfile
import time
import zipfile
from collections.abc import Iterable
from pathlib import Path
from typing import Any

import numpy as np

from hioc.errors import InvalidParameterError, ModelFileError

__all__ = [
    "FORMAT_VERSION",
    "check_saved_array",
    "check_saved_value",
    "load_model",
    "model_path",
    "save_model",
]

FORMAT_VERSION = 2
"""2: adds ``hioc_version`` and ``checksum``. Files of version 1 (no checksum) still load."""

_HEADER = "__header__"


# ------------------------------------------------------------------------------------------ paths
def _path_text(path: Any) -> str:
    if isinstance(path, bytes) or not isinstance(path, (str, os.PathLike)):
        raise InvalidParameterError(
            f"a model path must be a str or os.PathLike; got {type(path).__name__} {path!r}."
        )
    text = os.fspath(path)
    if not isinstance(text, str):
        raise InvalidParameterError(f"a model path must be text; got {text!r}.")
    if "\x00" in text:
        raise InvalidParameterError(
            f"the model path {text!r} contains a NUL byte, which no file name can hold; remove it."
        )
    if not text.strip():
        raise InvalidParameterError(
            f"the model path {text!r} is empty; give a file name such as 'model.npz'."
        )
    return text


def model_path(path: Any) -> Path:
    """The file :func:`save_model` writes for ``path``: ``path`` itself if it ends in ``.npz``,
    else ``path`` with ``.npz`` appended (``"dir/model"`` -> ``dir/model.npz``)."""
    text = _path_text(path)
    p = Path(text)
    if text.endswith((os.sep, "/")) or p.name in ("", ".", ".."):
        raise InvalidParameterError(
            f"the model path {text!r} names a directory; give a file name inside it, such as "
            f"{str(Path(text) / 'model.npz')!r}."
        )
    if p.is_dir():
        raise InvalidParameterError(
            f"the model path {text!r} is a directory; give a file name inside it, such as "
            f"{str(p / 'model.npz')!r}."
        )
    target = p if p.suffix == ".npz" else p.with_name(p.name + ".npz")
    if target.is_dir():
        raise InvalidParameterError(
            f"the model path {str(target)!r} is a directory; give a file name inside it, such as "
            f"{str(target / 'model.npz')!r}."
        )
    return target


def _find(path: Any) -> Path:
    """The file :func:`load_model` reads: ``path``, or ``path + '.npz'`` (what save wrote)."""
    text = _path_text(path)
    p = Path(text)
    if p.is_file():
        return p
    if p.suffix != ".npz":
        q = p.with_name(p.name + ".npz") if p.name else p
        if q.is_file():
            return q
    if p.is_dir():
        raise InvalidParameterError(
            f"the model path {text!r} is a directory, not a saved model; give the file's name."
        )
    raise InvalidParameterError(f"no saved model at {text!r}; check the path.")


# ----------------------------------------------------------------------------------------- header
def to_jsonable(value: Any) -> Any:
    """``json.dumps`` fallback for numpy scalars and arrays and paths (model headers, results)."""
    if isinstance(value, np.generic):
        return value.item()
    if isinstance(value, np.ndarray):
        return value.tolist()
    if isinstance(value, Path):
        return str(value)
    raise TypeError(f"cannot write a {type(value).__name__} as JSON")


def _canonical(body: dict[str, Any]) -> str:
    return json.dumps(body, sort_keys=True, allow_nan=True)


def _checksum(header_text: str, arrays: dict[str, np.ndarray]) -> str:
    h = hashlib.sha256()
    h.update(header_text.encode("utf-8"))
    for name in sorted(arrays):
        a = np.ascontiguousarray(arrays[name])
        h.update(f"\n{name}\n{a.dtype.str}\n{a.shape}\n".encode())
        h.update(a.data if a.size else b"")
    return "sha256:" + h.hexdigest()


def _hioc_version() -> str:
    try:
        from importlib.metadata import version

        return version("hioc")
    except Exception:  # not installed (run from a source tree): the header still works
        return "unknown"


# ------------------------------------------------------------------------------------------- save
def save_model(
    path: Any,
    kind: str,
    params: dict[str, Any],
    arrays: dict[str, np.ndarray],
    extra: dict[str, Any] | None = None,
) -> Path:
    """Write ``arrays`` and a checked header to ``path`` (``.npz`` appended if missing), atomically.

    Parameters
    ----------
    path : str or PathLike
        Target; its parent directories are created.
    kind : str
        The estimator's kind, e.g. ``"hioc.MaxEntIOC"``; :func:`load_model` checks it.
    params, extra : dict
        JSON-able hyperparameters and other state (numpy scalars and arrays become lists).
    arrays : dict of str to ndarray
        Numeric arrays (no object dtype).

    Returns
    -------
    Path
        The file written.
    """
    target = model_path(path)
    if _HEADER in arrays:
        raise InvalidParameterError(f"{_HEADER!r} is reserved in saved model arrays.")
    arrays = {name: np.asarray(a) for name, a in arrays.items()}
    for name, a in arrays.items():
        if a.dtype.hasobject:
            raise InvalidParameterError(
                f"array {name!r} of a saved model has dtype object; store numeric arrays only."
            )
    body = {
        "kind": kind,
        "format_version": FORMAT_VERSION,
        "hioc_version": _hioc_version(),
        "params": params,
        "extra": extra or {},
    }
    try:
        body = json.loads(
            json.dumps(body, default=to_jsonable)
        )  # plain JSON types: a stable checksum
    except (TypeError, ValueError) as exc:
        raise InvalidParameterError(f"cannot save the model to {str(target)!r}: {exc}.") from exc
    header = dict(body, checksum=_checksum(_canonical(body), arrays))
    members = {_HEADER: np.array(_canonical(header)), **arrays}
    try:
        target.parent.mkdir(parents=True, exist_ok=True)
        _atomic_write(target, lambda f: np.savez(f, **members))
    except OSError as exc:
        raise ModelFileError(
            f"could not save the model to {str(target)!r}: {exc.strerror or exc}; check that the "
            "directory is writable and has space (any old file there is unchanged)."
        ) from exc
    return target


_STALE_AGE = 86_400.0
"""Seconds after which a temporary this host cannot judge (another host's, or one without a
process id) counts as abandoned: no save takes a day between two writes."""


def _host() -> str:
    return re.sub(r"[^A-Za-z0-9_.]", "_", socket.gethostname()) or "host"


def _temporary_prefix(target: Path) -> str:
    """``.<name>.<host>-<pid>.``: hidden, and naming the process that writes it."""
    return f".{target.name}.{_host()}-{os.getpid()}."


def _process_gone(pid: int) -> bool:
    """True when no process ``pid`` runs on this machine (POSIX; False where it cannot tell)."""
    if os.name != "posix" or pid <= 0:
        return False
    try:
        os.kill(pid, 0)  # signal 0: only asks whether the process exists
    except ProcessLookupError:
        return True
    except OSError:  # it exists, under another user
        return False
    return False


def _remove_stale_temporaries(target: Path) -> list[Path]:
    """Delete the temporaries of killed saves of ``target``; return them.

    A ``.<name>.<host>-<pid>.*.tmp`` of this host goes when process ``pid`` is gone (a save still
    running, here or in another process, keeps its file); any other ``.<name>.*.tmp`` (another
    host's on a shared file system, or an older hioc's) only once unmodified for a day.
    """
    prefix = f".{target.name}."
    here, removed = _host(), []
    try:
        entries = list(os.scandir(target.parent))
    except OSError:
        return removed
    for entry in entries:
        name = entry.name
        if not (name.startswith(prefix) and name.endswith(".tmp")) or name == target.name:
            continue
        owner = re.fullmatch(r"(.+)-(\d+)\.[a-z0-9_]+", name[len(prefix) : -len(".tmp")])
        if owner is not None and owner[1] == here:
            pid = int(owner[2])
            stale = pid != os.getpid() and _process_gone(pid)
        else:
            try:
                stale = time.time() - entry.stat(follow_symlinks=False).st_mtime > _STALE_AGE
            except OSError:
                stale = False
        if stale and entry.is_file(follow_symlinks=False):
            with contextlib.suppress(OSError):
                os.unlink(entry.path)
                removed.append(Path(entry.path))
    return removed


def _atomic_write(target: Path, write: Any) -> None:
    """Write through ``write(file)`` to a temporary file beside ``target``, then rename over it;
    then delete what earlier, killed saves of ``target`` left (:func:`_remove_stale_temporaries`)."""
    fd, tmp = tempfile.mkstemp(dir=target.parent, prefix=_temporary_prefix(target), suffix=".tmp")
    try:
        with os.fdopen(fd, "wb") as f:
            write(f)
            f.flush()
            os.fsync(f.fileno())
        with contextlib.suppress(OSError):
            os.chmod(tmp, target.stat().st_mode & 0o777 if target.exists() else 0o644)
        os.replace(tmp, target)
    except BaseException:
        with contextlib.suppress(OSError):
            os.unlink(tmp)
        raise
    _fsync_directory(target.parent)
    _remove_stale_temporaries(target)


def _fsync_directory(directory: Path) -> None:
    """Make the rename durable (POSIX); a no-op where directories cannot be opened (Windows)."""
    try:
        fd = os.open(directory, os.O_RDONLY)
    except OSError:
        return
    try:
        os.fsync(fd)
    except OSError:
        pass
    finally:
        os.close(fd)


# ------------------------------------------------------------------------------------------- load
def load_model(
    path: Any, kind: str | Iterable[str]
) -> tuple[dict[str, Any], dict[str, np.ndarray]]:
    """Read and check a file written by :func:`save_model`.

    Parameters
    ----------
    path : str or PathLike
        The file, or the name given to ``save`` (``"dir/model"`` finds ``dir/model.npz``).
    kind : str or iterable of str
        The accepted kinds (an estimator's kind and older names of it).

    Returns
    -------
    header : dict
        ``kind``, ``format_version``, ``params`` (dict), ``extra`` (dict), and for format 2
        ``hioc_version`` and ``checksum``.
    arrays : dict of str to ndarray

    Raises
    ------
    InvalidParameterError
        No file at ``path``, or ``path`` is a directory or not a valid name.
    ModelFileError
        The file is not an intact hioc model of an accepted kind and a known format version.
    """
    kinds = (kind,) if isinstance(kind, str) else tuple(kind)
    p = _find(path)
    name = str(p)
    try:
        raw = p.read_bytes()
    except OSError as exc:
        raise ModelFileError(f"could not read {name!r}: {exc.strerror or exc}.") from exc
    members = _read_members(raw, name)
    header = _read_header(members.pop(_HEADER), name)
    if header["kind"] not in kinds:
        raise ModelFileError(
            f"{name!r} holds a {header['kind']!r} model, not a {kinds[0]!r}; load it with its own "
            "class."
        )
    if "checksum" in header:
        body = {k: v for k, v in header.items() if k != "checksum"}
        if _checksum(_canonical(body), members) != header["checksum"]:
            raise ModelFileError(
                f"{name!r} is corrupt: its checksum does not match its contents (was it edited or "
                "damaged?); save the model again."
            )
    elif header["format_version"] >= 2:
        raise ModelFileError(f"{name!r} is not a saved hioc model: its header has no checksum.")
    return header, members


def _read_members(raw: bytes, name: str) -> dict[str, np.ndarray]:
    if not raw:
        raise ModelFileError(
            f"{name!r} is empty (0 bytes), not a saved hioc model; save the model again."
        )
    if raw.startswith(b"\x93NUMPY"):
        raise ModelFileError(
            f"{name!r} is a single .npy array, not a saved hioc model (.npz written by save)."
        )
    if not raw.startswith(b"PK"):
        raise ModelFileError(f"{name!r} is not a saved hioc model (not an .npz archive).")
    members: dict[str, np.ndarray] = {}
    try:
        with zipfile.ZipFile(io.BytesIO(raw)) as archive:
            entries = archive.namelist()
            if f"{_HEADER}.npy" not in entries:
                raise ModelFileError(
                    f"{name!r} is not a saved hioc model: the archive has no hioc header."
                )
            for entry in entries:
                if not entry.endswith(".npy") or entry[:-4] in members:
                    raise ModelFileError(
                        f"{name!r} is not a saved hioc model: unexpected member {entry!r}."
                    )
                with archive.open(entry) as f:
                    members[entry[:-4]] = _read_npy(f, archive.getinfo(entry).file_size, entry)
    except ModelFileError as exc:
        if name in str(exc):
            raise
        raise ModelFileError(f"{name!r} is not a saved hioc model: {exc}") from exc
    except Exception as exc:
        # Untrusted bytes: the zip and .npy parsers can raise almost anything on a damaged
        # member (BadZipFile, EOFError, ValueError, SyntaxError, tokenize.TokenError, ...).
        raise ModelFileError(
            f"{name!r} is not a saved hioc model, or is truncated or corrupt "
            f"({type(exc).__name__}: {exc}); save the model again."
        ) from exc
    return members


def _read_npy(f: Any, size: int, entry: str) -> np.ndarray:
    """One ``.npy`` member, read without trusting its header: the data it claims must fit in the
    member's ``size`` bytes (a damaged shape cannot ask for terabytes), no object dtype."""
    fmt = np.lib.format
    version = fmt.read_magic(f)
    if version == (1, 0):
        shape, fortran, dtype = fmt.read_array_header_1_0(f)
    elif version == (2, 0):
        shape, fortran, dtype = fmt.read_array_header_2_0(f)
    else:
        raise ModelFileError(f"member {entry!r} has an unknown .npy version {version}.")
    if dtype.hasobject:
        raise ModelFileError(f"member {entry!r} holds Python objects, which are never loaded.")
    count = 1
    for n in shape:
        count *= int(n)
    n_bytes = count * dtype.itemsize
    if n_bytes > size:
        raise ModelFileError(
            f"member {entry!r} claims {n_bytes} bytes of data but holds at most {size}."
        )
    data = f.read(n_bytes)
    if len(data) != n_bytes:
        raise ModelFileError(f"member {entry!r} is truncated.")
    arr = np.frombuffer(data, dtype=dtype, count=count)
    return arr.reshape(shape, order="F" if fortran else "C").copy()


def _read_header(arr: np.ndarray, name: str) -> dict[str, Any]:
    if arr.dtype.kind != "U" or arr.shape != ():
        raise ModelFileError(f"{name!r} is not a saved hioc model: its header is not a string.")
    try:
        header = json.loads(str(arr[()]))
    except ValueError as exc:
        raise ModelFileError(
            f"{name!r} is not a saved hioc model: its header is not JSON ({exc})."
        ) from exc
    if not isinstance(header, dict):
        raise ModelFileError(
            f"{name!r} is not a saved hioc model: its header is a JSON {type(header).__name__}, "
            "not an object."
        )
    expected = {"kind": str, "format_version": int, "params": dict, "extra": dict}
    for key, cls in expected.items():
        if key not in header:
            raise ModelFileError(f"{name!r} is not a saved hioc model: its header has no {key!r}.")
        value = header[key]
        if not isinstance(value, cls) or isinstance(value, bool):
            raise ModelFileError(
                f"{name!r} is not a saved hioc model: header field {key!r} is {value!r}, not a "
                f"{cls.__name__}."
            )
    version = header["format_version"]
    if version < 1:
        raise ModelFileError(f"{name!r} has an invalid format version {version!r}.")
    if version > FORMAT_VERSION:
        raise ModelFileError(
            f"{name!r} was written by a newer hioc (format {version}, this one reads up to "
            f"{FORMAT_VERSION}); upgrade hioc."
        )
    if "checksum" in header and not isinstance(header["checksum"], str):
        raise ModelFileError(f"{name!r} is not a saved hioc model: its checksum is not a string.")
    return header


# ---------------------------------------------------------------------------- checks for loaders
def check_saved_array(
    arrays: dict[str, np.ndarray],
    key: str,
    *,
    ndim: int = 1,
    length: int | None = None,
    finite: bool = True,
) -> np.ndarray:
    """The saved array ``key`` as float64, checked: present, real numeric, ``ndim`` dimensions,
    ``length`` entries along the first axis (if given), finite (if asked).

    Raises :class:`ModelFileError` naming the array; loaders prefix the file name.
    """
    if key not in arrays:
        raise ModelFileError(f"the file has no {key!r} array.")
    a = arrays[key]
    if a.dtype.kind not in "iuf":
        raise ModelFileError(
            f"the {key!r} array has dtype {a.dtype}, not a real number type; the file is not a "
            "valid model."
        )
    if a.ndim != ndim:
        raise ModelFileError(f"the {key!r} array has shape {a.shape}, not {ndim} dimension(s).")
    if length is not None and a.shape[0] != length:
        raise ModelFileError(f"the {key!r} array has {a.shape[0]} entries, expected {length}.")
    out = a.astype(np.float64)
    if finite and not np.all(np.isfinite(out)):
        raise ModelFileError(f"the {key!r} array holds NaN or infinite values.")
    return out


def check_saved_value(extra: dict[str, Any], key: str, kind: Any, default: Any = ...) -> Any:
    """``extra[key]`` checked to be of ``kind`` ("real", "int", "bool", "str", list, dict), or
    ``default`` when missing (no default: required). Raises :class:`ModelFileError`."""
    if key not in extra:
        if default is ...:
            raise ModelFileError(f"the file's header has no {key!r}.")
        return default
    value = extra[key]
    ok = (
        {
            "real": isinstance(value, numbers.Real) and not isinstance(value, bool),
            "int": isinstance(value, int) and not isinstance(value, bool),
            "bool": isinstance(value, bool),
            "str": isinstance(value, str),
        }.get(kind)
        if isinstance(kind, str)
        else isinstance(value, kind)
    )
    if not ok:
        name = kind if isinstance(kind, str) else kind.__name__
        raise ModelFileError(f"the header's {key!r} is {value!r}, not a {name}.")
    return value
