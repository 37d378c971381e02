"""The msgpack-numpy codec alone: openpi's convention (bin keys), the four dtypes, refusals."""

import msgpack
import numpy as np
import pytest

from hymes_vla import protocol as p


@pytest.mark.parametrize("dtype", ["<f4", "<i8", "|u1", "|b1"])
def test_arrays_round_trip_in_openpi_convention(dtype):
    array = (np.arange(24).reshape(2, 3, 4) % 2).astype(dtype)
    frame = p.pack({"type": "x", "a": array})
    raw = msgpack.unpackb(frame, raw=False)
    # The outer keys are str, the array map's keys are bin, its data bin, its dtype a str.
    assert set(raw) == {"type", "a"}
    assert set(raw["a"]) == {b"__ndarray__", b"data", b"dtype", b"shape"}
    assert raw["a"][b"dtype"] == dtype and isinstance(raw["a"][b"data"], bytes)
    assert raw["a"][b"shape"] == [2, 3, 4]
    back = p.unpack(frame)["a"]
    assert back.dtype.str == dtype and back.shape == (2, 3, 4)
    np.testing.assert_array_equal(back, array)
    assert back.flags.writeable


def raw_array(dtype: str, shape, data: bytes) -> bytes:
    return msgpack.packb(
        {"type": "velocity", "seq": 3,
         "x": {b"__ndarray__": True, b"data": data, b"dtype": dtype, b"shape": list(shape)}},
        use_bin_type=True,
    )


@pytest.mark.parametrize("dtype", ["<c8", "|O", ">f4", "<f8", "<U4", "|V8"])
def test_refused_dtypes_are_bad_requests_that_keep_the_seq(dtype):
    message = p.unpack(raw_array(dtype, [2], b"\0" * 16))
    assert isinstance(message["x"], p.Refused) and p.request_seq(message) == 3
    with pytest.raises(p.ProtocolError) as err:
        p.get_array(message, "x", "<f4", (2,), p.request_seq(message))
    assert err.value.code == p.BAD_REQUEST and err.value.seq == 3
    assert "`x`" in err.value.message and dtype in err.value.message


def test_encoder_refuses_other_dtypes():
    for bad in (np.zeros(2, np.complex64), np.array([object()], dtype=object), np.zeros(2, np.float64)):
        with pytest.raises(TypeError):
            p.pack({"a": bad})


def test_data_length_and_shape_are_checked():
    short = p.unpack(raw_array("<f4", [2], b"\0" * 7))["x"]
    assert isinstance(short, p.Refused) and "needs 8 bytes" in short.reason
    negative = p.unpack(raw_array("<f4", [-1], b""))["x"]
    assert isinstance(negative, p.Refused) and "shape" in negative.reason
    message = p.unpack(raw_array("<f4", [2, 3], b"\0" * 24))
    with pytest.raises(p.ProtocolError) as err:
        p.get_array(message, "x", "<f4", (2, 4), 3)
    assert err.value.code == p.SHAPE and "[2, 4]" in err.value.message and "[2, 3]" in err.value.message


@pytest.mark.parametrize("frame", [b"\xc1", b"", msgpack.packb([1, 2]), msgpack.packb(3), b"\x81"])
def test_unreadable_frames_are_bad_requests(frame):
    with pytest.raises(p.ProtocolError) as err:
        p.unpack(frame)
    assert err.value.code == p.BAD_REQUEST and err.value.seq is None


def test_text_frames_and_oversized_frames_are_refused():
    with pytest.raises(p.ProtocolError) as err:
        p.unpack("{}")
    assert err.value.code == p.BAD_REQUEST
    with pytest.raises(p.ProtocolError) as err:
        p.unpack(b"\0" * (p.MAX_FRAME + 1))
    assert err.value.code == p.TOO_LARGE
