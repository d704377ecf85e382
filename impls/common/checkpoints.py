"""Checkpoint files that survive a crash at any moment, for any trainer: the training loop's
(``impls.common.run_files``) and the behaviour policy's online one (``impls.data.behaviour``).

    write_checkpoint(path, record)      record + its SHA-256 digest, to a temporary file (fsynced),
                                        the old file kept as ``<stem>.prev<suffix>``, then renamed
    read_checkpoint(path, required=...) the checkpoint, checked (readable, the keys, the digest);
                                        a damaged one falls back to the previous, moved aside

The file format is a framework's checkpoint container (:func:`impls.common.frameworks.framework`:
``save_checkpoint``/``load_checkpoint``/``digest_leaf``); the default is ``DEFAULT_CONTAINER``'s.
"""

from __future__ import annotations

import hashlib
import os
import pickle
import shutil
from pathlib import Path

import numpy as np

from impls.common.frameworks import DEFAULT_CONTAINER, framework

DAMAGED_SUFFIX = ".damaged"


class CheckpointDamaged(ValueError):
    """A checkpoint file cannot be read, or its contents do not match its digest."""


def state_digest(obj, container=None) -> str:
    """SHA-256 of a checkpoint's contents (nested dicts/lists of tensors, arrays and scalars): what
    the container's loader cannot tell, a flipped byte inside a tensor's data, changes it. A leaf
    the container knows (a tensor: its ``digest_leaf``) enters by the bytes it gives."""
    leaf = (container or framework(DEFAULT_CONTAINER)).digest_leaf
    h = hashlib.sha256()

    def feed(o) -> None:
        if isinstance(o, dict):
            h.update(b"{%d" % len(o))
            for k, v in o.items():
                feed(k)
                feed(v)
        elif isinstance(o, (list, tuple)):
            h.update(b"%s%d" % (b"[" if isinstance(o, list) else b"(", len(o)))
            for v in o:
                feed(v)
        elif (tensor := leaf(o)) is not None:
            h.update(tensor)
        elif isinstance(o, (np.ndarray, np.generic)):
            a = np.ascontiguousarray(o)
            h.update(f"A{a.dtype.str}{a.dtype.name}{a.shape}".encode())
            h.update(a.tobytes())
        elif o is None or isinstance(o, (bool, int, float, str, bytes)):
            h.update(f"{type(o).__name__}:{o!r};".encode())
        else:
            h.update(f"{type(o).__module__}.{type(o).__qualname__}:".encode())
            h.update(pickle.dumps(o, protocol=4))

    feed(obj)
    return h.hexdigest()


def previous_checkpoint_path(path: Path) -> Path:
    """``checkpoint.pt`` -> ``checkpoint.prev.pt``: where :func:`write_checkpoint` keeps the one before."""
    return path.with_name(f"{path.stem}.prev{path.suffix}")


def _load_checkpoint_file(path: Path, required: tuple[str, ...], container) -> dict:
    """A checkpoint file's contents, checked; CheckpointDamaged naming the file otherwise."""
    try:
        ck = container.load_checkpoint(path)
    except Exception as exc:  # torch.load raises OSError, EOFError, UnpicklingError, RuntimeError, ...
        first = str(exc).splitlines()[0][:200] if str(exc) else "no message"
        raise CheckpointDamaged(f"{path} is damaged: it cannot be read ({type(exc).__name__}: {first})") from exc
    if not isinstance(ck, dict) or any(k not in ck for k in required):
        raise CheckpointDamaged(f"{path} is damaged: it is not a checkpoint of this kind (expected a dict with "
                                f"{list(required)}, got {type(ck).__name__}"
                                + (f" with {sorted(map(str, ck))[:8]})" if isinstance(ck, dict) else ")"))
    digest = ck.get("digest")
    if digest is not None and digest != state_digest({k: v for k, v in ck.items() if k != "digest"}, container):
        raise CheckpointDamaged(f"{path} is damaged: its contents do not match the digest written with it")
    return ck                                  # checkpoints written before the digest existed load unchecked


def read_checkpoint(path: str | os.PathLike, *, required: tuple[str, ...], accept=None, echo=print,
                    container=None) -> dict | None:
    """The checkpoint at ``path`` (None when neither it nor its previous one exists), checked:
    readable, a dict with the ``required`` keys, contents matching its digest.

    A damaged (or missing) ``path`` falls back to :func:`previous_checkpoint_path` with a warning
    through ``echo``; once the previous one is accepted, the damaged file is moved aside to
    ``<name>.damaged``. ``accept(ck, path)`` is the caller's own check of a readable checkpoint (it
    raises to refuse one, e.g. of another run; a refusal is not damage and does not fall back).
    Both unusable raises CheckpointDamaged saying what is wrong with each and changes nothing.
    ``container``: a framework entry (:func:`~impls.common.frameworks.framework`) whose file format
    the checkpoint has (default: ``DEFAULT_CONTAINER``'s)."""
    container = container or framework(DEFAULT_CONTAINER)
    path = Path(path)
    prev = previous_checkpoint_path(path)
    if not path.exists() and not prev.exists():
        return None
    problems, ck, used = [], None, None
    for p in (path, prev):
        if not p.exists():
            problems.append(f"{p} does not exist")
            continue
        try:
            ck, used = _load_checkpoint_file(p, required, container), p
            break
        except CheckpointDamaged as err:
            problems.append(str(err))
    if ck is None:
        raise CheckpointDamaged(
            f"cannot resume the run in {path.parent}: {'; '.join(problems)}. Nothing was changed. To start the run "
            f"over, delete the directory {path.parent} (or train into another one) and rerun: the training state cannot "
            "be recovered from these files")
    if accept is not None:
        accept(ck, used)
    if used == prev:
        kept = ""
        if path.exists():
            aside = path.with_name(path.name + DAMAGED_SUFFIX)
            os.replace(path, aside)
            kept = f"; the damaged file is kept as {aside.name}"
        echo(f"[train] warning: {problems[0]}; resuming from the previous checkpoint {prev.name} at step "
             f"{ck.get('step', '?')} instead{kept}")
    return ck


def _fsync_dir(path: Path) -> None:
    try:
        fd = os.open(path, os.O_RDONLY)
    except OSError:
        return                                       # not possible on this platform (Windows)
    try:
        os.fsync(fd)
    except OSError:
        pass
    finally:
        os.close(fd)


def write_checkpoint(path: str | os.PathLike, record: dict, container=None) -> None:
    """Write ``record`` (plus a ``digest`` of it) to ``path`` so that a crash at any moment leaves a
    readable checkpoint: the new state goes to a temporary file in the same directory (fsynced), the
    current ``path`` becomes :func:`previous_checkpoint_path` (by a hard link, so ``path`` never goes
    missing), then the temporary file is renamed over ``path`` and the directory fsynced.
    ``container``: as for :func:`read_checkpoint`."""
    container = container or framework(DEFAULT_CONTAINER)
    path = Path(path)
    record = {**{k: v for k, v in record.items() if k != "digest"}}
    record["digest"] = state_digest(record, container)
    prev = previous_checkpoint_path(path)
    tmp, prev_tmp = path.with_name(f".{path.name}.tmp"), path.with_name(f".{prev.name}.tmp")
    with open(tmp, "wb") as fh:
        container.save_checkpoint(record, fh)
        fh.flush()
        os.fsync(fh.fileno())
    if path.exists():
        if prev_tmp.exists():
            prev_tmp.unlink()
        try:
            os.link(path, prev_tmp)
        except OSError:                              # no hard links on this file system
            shutil.copyfile(path, prev_tmp)
        os.replace(prev_tmp, prev)
    os.replace(tmp, path)
    _fsync_dir(path.parent)
