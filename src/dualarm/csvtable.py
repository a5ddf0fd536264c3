"""The one reader of numeric CSV tables (seam point files, calibration point files).

A table is a header row of column names, then one row of numbers per data
row.  One behaviour for every file dualarm reads:

* UTF-8 (a byte-order mark is fine); blank lines and rows whose first cell
  starts with ``#`` are skipped;
* column names are case-insensitive and may come in any order; a column the
  caller does not know is an error naming the column and the file (a silently
  ignored column is how an ``x_mm`` file gets read as metres), except the two
  annotation columns :data:`ANNOTATIONS` (``label``, ``note``: any text, kept
  as text); so are a
  missing or repeated column, and one column of a group that goes together
  (``roll, pitch, yaw``) without the others;
* every cell must be a finite number: an empty, non-numeric, NaN or infinite
  cell, or a row with a different number of cells than the header, is an
  error naming the file, the data row (1-based, the first row after the
  header is data row 1), its line in the file and the column.

Errors are :class:`~dualarm.errors.ConfigError` with a one-line message.
"""

from __future__ import annotations

import csv
import io
import math
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from dualarm.errors import ConfigError

#: text columns every table may carry (a point's name, a remark); kept, never read as numbers
ANNOTATIONS = ("label", "note")


@dataclass(frozen=True)
class Table:
    """A numeric table read by :func:`read_table`."""

    path: Path
    #: the columns present, lower-case, in file order
    columns: tuple[str, ...]
    #: column name -> (rows,) float values
    values: dict[str, np.ndarray]
    #: the file line of every data row
    lines: tuple[int, ...]
    #: the file line of the header
    header_line: int
    #: annotation column name -> (rows,) strings
    text: dict[str, tuple[str, ...]] | None = None

    @property
    def rows(self) -> int:
        return len(self.lines)

    def has(self, name: str) -> bool:
        return name in self.values

    def stack(self, names: Sequence[str]) -> np.ndarray:
        """(rows, len(names)) array of the given columns."""
        return np.column_stack([self.values[n] for n in names]) if self.rows else np.empty((0, len(names)))

    def where(self, i: int) -> str:
        """``data row i+1 (line n)`` for 0-based data row ``i``."""
        return f"data row {i + 1} (line {self.lines[i]})"


def _err(path: Path, message: str, field: str | None) -> ConfigError:
    return ConfigError(f"{path}: {message}", field, prefix=False)


def read_table(
    path,
    required: Sequence[str],
    optional: Sequence[str] = (),
    together: Sequence[Sequence[str]] = (),
    field: str = "file",
) -> Table:
    """Read ``path`` (see the module docstring): ``required`` columns, ``optional`` ones, nothing else.

    ``together``: groups of optional columns that must all be present or all
    absent.  ``field`` names the option or key the file came from (for the
    errors that concern the whole file).
    """
    p = Path(path)
    try:
        text = p.read_text(encoding="utf-8-sig")
    except FileNotFoundError:
        raise _err(p, "no such file", field) from None
    except IsADirectoryError:
        raise _err(p, "is a directory, not a CSV file", field) from None
    except UnicodeDecodeError:
        raise _err(p, "not a UTF-8 text file", field) from None
    except OSError as exc:
        raise _err(p, f"cannot read ({exc.strerror or exc})", field) from None
    rows: list[tuple[int, list[str]]] = []  # (line where the row starts, cells)
    reader = csv.reader(io.StringIO(text))
    start = 1
    try:
        for row in reader:
            if any(c.strip() for c in row) and not row[0].lstrip().startswith("#"):
                rows.append((start, row))
            start = reader.line_num + 1
    except csv.Error as exc:
        raise _err(p, f"line {reader.line_num}: not valid CSV ({exc})", field) from None
    known = [c.lower() for c in (*required, *optional, *ANNOTATIONS)]
    if not rows:
        raise _err(p, f"empty file (expected a header with the columns {','.join(required)})", field)
    header_line, header = rows[0]
    names = [h.strip().lower() for h in header]
    for i, name in enumerate(names):
        if name not in known:
            raise _err(
                p,
                f"header (line {header_line}) column {i + 1}: unknown column {header[i].strip()!r} "
                f"(allowed: {', '.join(known)})",
                header[i].strip() or field,
            )
        if names.index(name) != i:
            raise _err(p, f"header (line {header_line}): column {name!r} appears {names.count(name)} times", name)
    for name in required:
        if name.lower() not in names:
            raise _err(
                p,
                f"header (line {header_line}): missing column {name!r} (the header must contain "
                f"{','.join(required)}; found {','.join(names)})",
                name,
            )
    for group in together:
        have = [g for g in group if g.lower() in names]
        if have and len(have) != len(group):
            missing = [g for g in group if g.lower() not in names]
            raise _err(
                p,
                f"header (line {header_line}): columns {', '.join(have)} need {', '.join(missing)} too "
                f"({', '.join(group)} go together)",
                missing[0],
            )
    data = np.empty((len(rows) - 1, len(names)))
    for k, (line, row) in enumerate(rows[1:]):
        where = f"data row {k + 1} (line {line})"
        if len(row) != len(names):
            raise _err(p, f"{where}: {len(row)} values but the header has {len(names)} columns", field)
        for j, name in enumerate(names):
            if name in ANNOTATIONS:
                continue
            cell = row[j].strip()
            if not cell:
                raise _err(p, f"{where}, column {name!r}: missing value", name)
            try:
                v = float(cell)
            except ValueError:
                raise _err(p, f"{where}, column {name!r}: not a number: {cell!r}", name) from None
            if not math.isfinite(v):
                raise _err(p, f"{where}, column {name!r}: not a finite number: {cell!r}", name)
            data[k, j] = v
    return Table(
        path=p,
        columns=tuple(names),
        values={n: data[:, j].copy() for j, n in enumerate(names) if n not in ANNOTATIONS},
        lines=tuple(line for line, _ in rows[1:]),
        header_line=header_line,
        text={n: tuple(r[j].strip() for _, r in rows[1:]) for j, n in enumerate(names) if n in ANNOTATIONS},
    )


__all__ = ["ANNOTATIONS", "Table", "read_table"]
