"""CSV files: outputs (a header and rows of text, ``\\n`` line ends) written atomically; inputs read from a
regular file only (:func:`ctem.io.inputs.regular_file`), every decoding or CSV error one line naming the file."""

from __future__ import annotations

import csv
import io
from collections.abc import Iterable, Sequence
from pathlib import Path

from ctem.errors import CtemError
from ctem.io.atomic import write_bytes
from ctem.io.inputs import read_text


def write_csv(path: Path | str, header: Sequence[str], rows: Iterable[Sequence[str]]) -> None:
    """Write ``header`` and ``rows`` (already formatted cells) to ``path`` through the ``csv`` module."""
    buf = io.StringIO()
    writer = csv.writer(buf, lineterminator="\n")
    writer.writerow(header)
    writer.writerows(rows)
    write_bytes(path, buf.getvalue().encode())


def read_csv_rows(path: Path | str, what: str = "CSV file") -> list[list[str]]:
    """The rows of the CSV file ``path`` (UTF-8, a byte-order mark allowed), each cell stripped; a file that is not
    a regular file, not UTF-8 or not CSV (a NUL byte, an unterminated quote at the end, a field over the csv
    module's limit) is a CtemError naming the file and line."""
    text = read_text(path, what)
    reader = csv.reader(io.StringIO(text, newline=""))
    rows: list[list[str]] = []
    try:
        for row in reader:
            rows.append([c.strip() for c in row])
    except csv.Error as e:
        raise CtemError(f"{path}, line {reader.line_num}: not a readable CSV row ({e})") from None
    return rows




def is_number(text: str) -> bool:
    """Whether ``text`` reads as a number (``float`` accepts it: also ``nan`` and ``inf``)."""
    try:
        float(text)
        return True
    except ValueError:
        return False


__all__ = ["is_number", "read_csv_rows", "write_csv"]
