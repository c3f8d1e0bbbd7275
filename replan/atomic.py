"""Files written whole or not at all: a temporary file beside the target, renamed over it.

A reader never sees a half-written file, and a write that fails or is killed midway leaves the
previous file as it was. Only a regular file or a new path is written: a device, a FIFO, a
folder or a symbolic link at the target is refused (a rename over ``/dev/null`` would replace the
system's device with a file). The temporary name is unique (process id and a random token) and keeps
the target's suffix, so that writers that infer the format from it (``savefig``, ``to_csv``'s
compression) still do; it starts with a dot, so a stray one (from a SIGKILL) is a hidden file.
"""

from __future__ import annotations

import contextlib
import os
import secrets
import stat
from collections.abc import Iterator
from pathlib import Path
from typing import Any

__all__ = ["atomic_write", "save_figure", "write_text"]


def _temporary_name(path: Path) -> Path:
    token = f"{os.getpid()}.{secrets.token_hex(4)}"
    return path.with_name(f".{path.name}.{token}.tmp{path.suffix}")


def _check_target(path: Path) -> None:
    """``ValueError`` if something other than a regular file is at ``path``."""
    try:
        mode = os.lstat(path).st_mode
    except FileNotFoundError:
        return
    if not stat.S_ISREG(mode):
        kind = (
            "a folder"
            if stat.S_ISDIR(mode)
            else "a symbolic link"
            if stat.S_ISLNK(mode)
            else "a FIFO"
            if stat.S_ISFIFO(mode)
            else "a device"
            if stat.S_ISCHR(mode) or stat.S_ISBLK(mode)
            else "not a regular file"
        )
        raise ValueError(
            f"will not write {path}: it is {kind}, not a regular file (give a new path or a "
            "regular file's)"
        )


def _fsync(path: Path) -> None:
    with contextlib.suppress(OSError):
        fd = os.open(path, os.O_RDONLY)
        try:
            os.fsync(fd)
        finally:
            os.close(fd)


@contextlib.contextmanager
def atomic_write(path: str | Path) -> Iterator[Path]:
    """Yield a temporary path to write ``path``'s new content to; on success it replaces
    ``path`` (``os.replace``), on any exception (``KeyboardInterrupt`` too) it is removed.
    ``ValueError`` if ``path`` is there and not a regular file (before anything is written).

    The parent folder is created. Example::

        with atomic_write(folder / "table.csv") as tmp:
            frame.to_csv(tmp, index=False)
    """
    path = Path(path)
    _check_target(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = _temporary_name(path)
    try:
        yield tmp
        if not tmp.exists():
            raise FileNotFoundError(f"nothing was written to {tmp} for {path}")
        _check_target(path)  # what is there now, not what was there when the write began
        _fsync(tmp)
        os.replace(tmp, path)
    except BaseException:
        with contextlib.suppress(OSError):
            tmp.unlink()
        raise


def write_text(path: str | Path, text: str) -> Path:
    """Write ``text`` (UTF-8) to ``path`` atomically; return the path."""
    path = Path(path)
    with atomic_write(path) as tmp:
        tmp.write_text(text, encoding="utf-8")
    return path


def save_figure(fig: Any, path: str | Path, **savefig_kwargs: Any) -> Path:
    """``fig.savefig(path, **savefig_kwargs)`` atomically (the format from ``path``'s suffix
    unless ``format`` is given); return the path."""
    path = Path(path)
    savefig_kwargs.setdefault("format", path.suffix.lstrip(".") or None)
    with atomic_write(path) as tmp:
        fig.savefig(tmp, **savefig_kwargs)
    return path
