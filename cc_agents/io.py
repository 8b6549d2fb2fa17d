"""Atomic file writes: the whole file or the previous one, never half of it.

Every file the project writes (trees, reports, plots, videos, benchmark results) goes through
:func:`write_atomic` (or :func:`save_atomic`, for a library's saver that takes a file name): the
data goes to a temporary file in the target's folder, is flushed to disk and renamed over the
target (``os.replace``, atomic on POSIX and Windows within one file system). A reader sees the old
file or the new one; an error leaves the old one and no temporary file. The file gets the usual
permissions (``0o666`` less the umask), not ``tempfile``'s ``0o600``.
:func:`json_argument` reads the JSON that command-line flags take (inline, or a file's path);
:func:`replace_doc_block` rewrites one generated block of a Markdown document.
"""

from __future__ import annotations

import json
import os
import re
import secrets
from collections.abc import Callable
from pathlib import Path
from typing import Any


def write_atomic(path: str | os.PathLike, data: bytes | str) -> Path:
    """Write ``data`` (bytes, or text as UTF-8) to ``path`` atomically; returns the path.

    The parent folders are created. Raises ``TypeError`` for other data, and whatever the write
    or the rename raises (``OSError``), leaving no temporary file behind.
    """
    if isinstance(data, str):
        data = data.encode("utf-8")
    elif not isinstance(data, (bytes, bytearray, memoryview)):
        raise TypeError(f"write_atomic writes bytes or str, not {type(data).__name__}")
    payload = bytes(data)

    def write(tmp: str) -> None:
        with open(tmp, "wb") as f:
            f.write(payload)

    return save_atomic(path, write)


def save_atomic(path: str | os.PathLike, save: Callable[[str], object]) -> Path:
    """Let ``save(file_name)`` write a file, as a library's own saver does (SB3's
    ``VecNormalize.save``), and put it at ``path`` atomically; returns the path.

    ``save`` writes a fresh temporary file in ``path``'s folder, which is flushed to disk and renamed
    over ``path``. Whatever ``save`` or the rename raises propagates, leaving no temporary file.
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    while True:
        tmp = path.with_name(f".{path.name}.{secrets.token_hex(4)}.tmp")
        try:
            # O_EXCL: a new file of our own; mode 0o666 lets the umask decide the permissions.
            os.close(os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o666))
            break
        except FileExistsError:
            continue
    try:
        save(str(tmp))
        with open(tmp, "rb+") as f:
            os.fsync(f.fileno())
        os.replace(tmp, path)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise
    return path


def write_json_atomic(path: str | os.PathLike, obj: Any) -> Path:
    """Write ``obj`` as JSON (indent 1; NaN and infinities refused) to ``path`` atomically.

    Raises ``ValueError`` for non-finite floats and ``TypeError`` for objects JSON cannot hold,
    before anything is written.
    """
    return write_atomic(path, json.dumps(obj, indent=1, allow_nan=False))


def json_argument(text: str, flag: str, example: str) -> Any:
    """The JSON value of a command-line flag: ``text`` itself, or the file it names when it does not
    start like JSON (``[`` or ``{``). Raises ``argparse.ArgumentTypeError`` naming ``flag`` and
    showing ``example`` for an unreadable file or invalid JSON (argparse's type convention)."""
    import argparse

    if not text.lstrip().startswith(("[", "{")):
        try:
            text = Path(text).read_text()
        except OSError as error:
            raise argparse.ArgumentTypeError(
                f"{flag} must be JSON or a JSON file's path: cannot read {text!r} ({error.strerror})"
            ) from None
    try:
        return json.loads(text)
    except json.JSONDecodeError as error:
        raise argparse.ArgumentTypeError(f"{flag} is not valid JSON ({error}); {example}") from None


def replace_doc_block(doc: str | os.PathLike, kind: str, name: str, text: str) -> Path:
    """Replace the block of ``doc`` between ``<!-- KIND:NAME -->`` and ``<!-- /KIND:NAME -->`` with
    ``text`` (atomically; one newline after the start marker and before the end marker, whether
    ``text`` ends with one or not); a block the document lacks is appended at its end, and a
    missing document is created. The scripts of ``experiments/`` write their tables into ``docs/``
    this way."""
    path = Path(doc)
    content = path.read_text() if path.exists() else ""
    start, end = f"<!-- {kind}:{name} -->", f"<!-- /{kind}:{name} -->"
    block = f"{start}\n{text.removesuffix(chr(10))}\n{end}"
    pattern = re.compile(re.escape(start) + ".*?" + re.escape(end), re.S)
    if pattern.search(content):
        updated = pattern.sub(lambda _: block, content)
    else:
        updated = f"{content.rstrip()}\n\n{block}\n".lstrip()
    return write_atomic(path, updated)
