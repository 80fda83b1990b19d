"""Reading a user's files: one place that turns every way a file can be wrong (missing,
a folder, a device, binary, not UTF-8, not JSON) into a one-line `InputError` that names
the path and what the file should be.  The formats' own readers (scenarios, trajectory
CSV, summaries) read through these."""

from __future__ import annotations

import json
from pathlib import Path

from climbot.runtime.errors import InputError

MAX_TEXT_BYTES = 256 * 2**20
"""A user's text file is refused above this size (a device such as /dev/zero, or the
wrong file): climbot's largest files, a long climb's trajectory, are a few MB."""


def read_text_file(path, expected: str, option: str | None = None) -> str:
    """The text of a user's file, decoded as UTF-8.

    Args:
        expected: what the file should be, for the messages.
        option: the library's name of the argument that gave the path (the messages
            then say `option = path`), or None.

    Raises:
        InputError: the file is missing, a folder, unreadable, over MAX_TEXT_BYTES or not
            UTF-8 text; the message names the path and `expected`.
    """
    path = Path(path)
    given = f"{option} = {path}" if option else str(path)
    try:
        if path.is_dir():
            raise IsADirectoryError
        with open(path, "rb") as fh:
            blob = fh.read(MAX_TEXT_BYTES + 1)
        if len(blob) > MAX_TEXT_BYTES:
            raise InputError(f"{given}: over {MAX_TEXT_BYTES // 2**20} MB, not a climbot "
                             f"file; give {expected}", option)
        return blob.decode("utf-8")
    except UnicodeDecodeError as exc:
        raise InputError(f"{given}: not a text file (byte {exc.start} is not UTF-8); give "
                         f"{expected}", option) from None
    except IsADirectoryError:
        raise InputError(f"{given} is a folder; give {expected}", option) from None
    except OSError as exc:
        raise InputError(f"{given}: cannot be read ({exc.strerror or exc}); give "
                         f"{expected}", option) from None


def read_json_file(path, expected: str) -> dict:
    """A user's JSON file that holds one object (see read_text_file for the errors)."""
    try:
        data = json.loads(read_text_file(path, expected))
    except json.JSONDecodeError as exc:
        raise InputError(f"{path}: not valid JSON ({exc.msg} at line {exc.lineno}); give "
                         f"{expected}") from None
    if not isinstance(data, dict):
        raise InputError(f"{path}: holds a JSON {type(data).__name__}, not an object; give "
                         f"{expected}")
    return data
