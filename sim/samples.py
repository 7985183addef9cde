"""Per-trial time series as one compressed blob (``np.savez_compressed``).

A blob holds named 1-D float columns of equal length; the station's
``sample_schema`` documents names and units.
"""

from __future__ import annotations

import io
import zipfile
from typing import Any

import numpy as np
import numpy.typing as npt

__all__ = ["decode", "encode"]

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
