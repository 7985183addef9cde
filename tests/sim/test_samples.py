"""Samples blob: encode/decode round trip and validation."""

from __future__ import annotations

import numpy as np
import pytest

from sim.samples import decode, encode


def test_round_trip_keeps_names_dtypes_and_values() -> None:
    cols = {
        "t": np.arange(5, dtype=np.float64) * 0.025,
        "q_b": np.linspace(0, 1, 5).astype(np.float32),
    }
    out = decode(encode(cols))
    assert set(out) == {"t", "q_b"}
    assert out["q_b"].dtype == np.float32
    np.testing.assert_array_equal(out["t"], cols["t"])
    np.testing.assert_array_equal(out["q_b"], cols["q_b"])


@pytest.mark.parametrize(
    "cols",
    [
        {"a": np.zeros(3), "b": np.zeros(4)},
        {"a": np.zeros((3, 2))},
        {"a": np.zeros(3, dtype=np.int64)},
    ],
)
def test_encode_refuses_ragged_multidimensional_or_integer_columns(cols: dict) -> None:
    with pytest.raises(ValueError):
        encode(cols)


def test_decode_refuses_garbage() -> None:
    with pytest.raises(ValueError):
        decode(b"not a zip")
