"""Strings that cross a file's edge: cut before a message or a figure shows them, and checked for what an
HDF5 (netCDF-4) attribute can store before a run writes them.

A file granwarp reads (a scene, a summary) may hold a value of any size; a message or a figure that
shows it whole can take minutes (matplotlib laying out megabytes of text) or fill a terminal, so every
such value is shown through `cut` or `shown`.
"""

from __future__ import annotations

SHOWN = 200  # characters of a value from a file that a message or a figure shows (then "...")
STORED = 65_536  # characters of one free-text value a scene carries into a file's attributes (description)
KEPT = 1 << 22  # characters of one string read from a file that a reader keeps (a scene's text is less)


def cut(text, limit: int = SHOWN) -> str:
    """`text` (str or bytes, decoded leniently) of at most `limit` characters, "..." marking a cut."""
    if isinstance(text, bytes):
        text = text[: 4 * limit + 4].decode("utf-8", "replace")
    text = str(text)
    return text if len(text) <= limit else text[:limit] + "..."


def line(text, limit: int = SHOWN) -> str:
    """`text` cut (as `cut`) and kept to one line of a message: its line breaks written as \\n."""
    return cut(text, limit).replace("\r", "\\r").replace("\n", "\\n")


def shown(value, limit: int = SHOWN) -> str:
    """repr(value) for a message, cut to `limit` characters; a string longer than a message can hold is
    cut before its repr is made, and a value nested too deeply for repr says so."""
    if isinstance(value, (str, bytes)) and len(value) > limit:
        return cut(repr(value[: limit + 1]), limit)
    try:
        return cut(repr(value), limit)
    except RecursionError:
        return f"a {type(value).__name__} nested too deeply to show"


def storable_problem(value: str, limit: int = STORED) -> str | None:
    """Why `value` cannot be written as an HDF5 string attribute granwarp and netCDF readers read back
    (None: it can): no NUL character (HDF5 ends C strings there), valid UTF-8 (no lone surrogates),
    at most `limit` characters."""
    if "\x00" in value:
        return f"holds a NUL character (at position {value.index(chr(0))}), which HDF5 cannot store in a string"
    try:
        value.encode("utf-8")
    except UnicodeEncodeError as e:
        return f"is not valid UTF-8 (a lone surrogate at position {e.start}), which HDF5 cannot store"
    if len(value) > limit:
        return f"is {len(value)} characters long; at most {limit} are stored in a summary"
    return None
