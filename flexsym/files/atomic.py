"""Files written whole or not at all: a temporary file beside the target, then a rename."""

from __future__ import annotations

import os
import secrets
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

from flexsym.errors import InputError


@contextmanager
def atomic_path(path: str | os.PathLike) -> Iterator[Path]:
    """A fresh temporary path beside `path` to write; when the block ends normally it replaces `path`
    (os.replace), so readers see the old file or the whole new one, never a half-written one; otherwise it is
    removed. OSError from the block or the rename propagates (the caller names the file in its message)."""
    p = Path(path)
    temporary = p.with_name(f".{p.name}.{os.getpid()}.{secrets.token_hex(4)}.tmp")
    try:
        yield temporary
        os.replace(temporary, p)
    except BaseException:
        temporary.unlink(missing_ok=True)
        raise


def write_text(path: str | os.PathLike, text: str) -> None:
    """Write UTF-8 text with "\\n" line ends through `atomic_path`; a new file's mode is what the umask makes it,
    as with a plain open()."""
    with atomic_path(path) as temporary, open(temporary, "x", encoding="utf-8", newline="\n") as file:
        file.write(text)
        file.flush()
        os.fsync(file.fileno())


def write_text_atomic(path: str | os.PathLike, text: str) -> None:
    """Write a whole file or nothing (`write_text`), making its folder if needed."""
    p = Path(path)
    try:
        p.parent.mkdir(parents=True, exist_ok=True)
        write_text(p, text)
    except OSError as exc:
        raise InputError(f"{p}: cannot write ({exc.strerror})") from None
