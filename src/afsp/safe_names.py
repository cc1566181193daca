"""File names made from user text (scenario names, scene labels): a safe slug, never the text itself.

A scenario's ``name`` is whatever its file says — ``../../escaped``, ``/etc/x``, a name with a NUL or a newline.
:func:`file_stem` keeps letters, digits, ``.``, ``_`` and ``-`` (at most :data:`MAX_SLUG_CHARS`, no leading dot,
so never ``..`` nor a hidden file) and, when that changed the text, adds a hash of the original so that two names
that slug alike still get two files.
"""

from __future__ import annotations

import hashlib
import re

MAX_SLUG_CHARS = 40
_UNSAFE = re.compile(r"[^A-Za-z0-9._-]+")
SAFE_STEM = re.compile(r"^[A-Za-z0-9_-][A-Za-z0-9._-]{0,99}$")
"""What every stem :func:`file_stem` makes (and what a stored file's id must be to be read back)."""


def short_hash(text: str, chars: int = 8) -> str:
    return hashlib.sha256(text.encode("utf-8", "surrogatepass")).hexdigest()[:chars]


def slug(text: str) -> str:
    """``text`` reduced to safe characters (possibly empty)."""
    return _UNSAFE.sub("-", text).lstrip(".-")[:MAX_SLUG_CHARS].rstrip(".-")


def file_stem(text: str) -> str:
    """A file-name stem for ``text``: the text itself when it is already safe, else its slug plus a hash."""
    safe = slug(text)
    return safe if safe == text and safe else f"{safe or 'unnamed'}-{short_hash(text)}"
