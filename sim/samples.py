"""Per-trial time series: a preallocated buffer while a trial runs, then one compressed blob.

:class:`SampleBuffer` holds a trial's samples as one ``(rows, columns)`` float64 array,
allocated once per trial (or reused when it is big enough), so that a control tick
writes its row with one assignment and builds no dict or list. A blob
(``np.savez_compressed``) holds named 1-D float columns of equal length; the
station's ``sample_schema`` documents names and units.
"""

from __future__ import annotations

import io
import zipfile
from collections.abc import Iterable
from typing import Any

import numpy as np
import numpy.typing as npt

__all__ = ["SampleBuffer", "decode", "encode"]


class SampleBuffer:
    """A trial's samples, preallocated: row ``i`` is control tick ``i``, one column per name.

    Parameters
    ----------
    names : iterable of str
        The columns, in the order of a row (a station's ``sample_schema``).
    rows : int
        Ticks to make room for now (:meth:`start` makes room for each trial).

    Attributes
    ----------
    data : (rows, columns) float64 array
        The rows of the trial in progress; rows not yet written are zero.
    """

    def __init__(self, names: Iterable[str], rows: int = 0) -> None:
        self.names: tuple[str, ...] = tuple(names)
        self.index: dict[str, int] = {name: j for j, name in enumerate(self.names)}
        self._store = np.zeros((max(0, int(rows)), len(self.names)))
        self.data = self._store
        self.allocations = 1

    def start(self, rows: int) -> None:
        """A new trial of ``rows`` ticks: every row zero, memory reused when it fits."""
        rows = int(rows)
        if rows > self._store.shape[0]:
            self._store = np.zeros((rows, len(self.names)))
            self.allocations += 1
        else:
            self._store[:rows] = 0.0
        self.data = self._store[:rows]

    def row(self, i: int, values: Any) -> None:
        """Write tick ``i``: ``values`` in column order (a tuple or an array)."""
        self.data[i] = values

    def column(self, name: str) -> npt.NDArray[np.float64]:
        """The column ``name`` of the trial in progress (a view)."""
        return self.data[:, self.index[name]]

    def views(self) -> dict[str, npt.NDArray[np.float64]]:
        """Every column by name (views into :attr:`data`)."""
        return {name: self.data[:, j] for j, name in enumerate(self.names)}

    def columns(self, rows: int | None = None) -> dict[str, npt.NDArray[np.float64]]:
        """The first ``rows`` rows (default: all) as contiguous column copies."""
        block = self.data if rows is None else self.data[:rows]
        cols = np.ascontiguousarray(block.T)
        return {name: cols[j] for j, name in enumerate(self.names)}


_ALLOWED = (np.float64, np.float32)


def _validate(samples: dict[str, npt.NDArray[np.floating]]) -> None:
    lengths = set()
    for name, col in samples.items():
        if not isinstance(name, str) or not name.isidentifier():
            raise ValueError(f"column name {name!r} must be an identifier")
        arr = np.asarray(col)
        if arr.ndim != 1:
            raise ValueError(f"column {name!r} must be 1-D, got shape {arr.shape}")
        if arr.dtype.type not in _ALLOWED:
            raise ValueError(f"column {name!r} must be float64 or float32, got {arr.dtype}")
        lengths.add(arr.shape[0])
    if len(lengths) > 1:
        raise ValueError(f"columns differ in length: {sorted(lengths)}")


def encode(samples: dict[str, npt.NDArray[np.floating]]) -> bytes:
    """Serialize equal-length float columns into compressed ``.npz`` bytes.

    Raises
    ------
    ValueError
        If a column is not 1-D float64/float32 or the lengths differ.
    """
    _validate(samples)
    buf = io.BytesIO()
    arrays: dict[str, Any] = {k: np.asarray(v) for k, v in samples.items()}
    np.savez_compressed(buf, **arrays)
    return buf.getvalue()


def decode(data: bytes) -> dict[str, npt.NDArray[np.floating]]:
    """Inverse of :func:`encode`; refuses pickled objects and malformed blobs."""
    try:
        with np.load(io.BytesIO(data), allow_pickle=False) as npz:
            out = {name: np.array(npz[name]) for name in npz.files}
    except (zipfile.BadZipFile, OSError, ValueError) as exc:
        raise ValueError(f"not a samples blob: {exc}") from exc
    _validate(out)
    return out
