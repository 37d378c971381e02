"""The hymes-velocity/1 wire format (host/policy/VELOCITY_PROTOCOL.md): msgpack maps with str keys,
numpy arrays in openpi's msgpack-numpy convention (a map with bin keys `__ndarray__`, `data`,
`dtype`, `shape`), only four dtypes, nothing ever pickled, and the typed `error` replies.

Everything here is pure numpy + msgpack so the codec can be tested without torch.
"""

from __future__ import annotations

import math
from typing import Any

import msgpack
import numpy as np

PROTOCOL = "hymes-velocity"
VERSION = 1

# A frame over this is answered `too-large`.
MAX_FRAME = 64 * 1024 * 1024

# The only dtypes either side sends or accepts, by numpy's dtype string.
DTYPES: dict[str, np.dtype] = {
    "<f4": np.dtype("<f4"),
    "<i8": np.dtype("<i8"),
    "|u1": np.dtype("|u1"),
    "|b1": np.dtype("|b1"),
}

# The error codes of the protocol.
BAD_REQUEST = "bad-request"
SHAPE = "shape"
UNKNOWN_PREFIX = "unknown-prefix"
TOO_LARGE = "too-large"
INTERNAL = "internal"


class ProtocolError(Exception):
    """A request the server answers with an `error` frame (the connection stays usable)."""

    def __init__(self, code: str, message: str, seq: int | None = None):
        super().__init__(f"{code}: {message}")
        self.code = code
        self.message = message
        self.seq = seq


# ---------------------------------------------------------------------------------------------
# Encoding


def _encode_default(obj: Any) -> Any:
    if isinstance(obj, np.ndarray):
        return encode_array(obj)
    if isinstance(obj, np.generic):
        return obj.item()
    raise TypeError(f"cannot encode {type(obj).__name__}")


def encode_array(array: np.ndarray) -> dict[bytes, Any]:
    """One ndarray as openpi's msgpack-numpy map (bin keys, C-order bytes)."""
    array = np.ascontiguousarray(array)
    if array.dtype.str not in DTYPES:
        raise TypeError(f"dtype {array.dtype.str} is not one of {sorted(DTYPES)}")
    return {
        b"__ndarray__": True,
        b"data": array.tobytes(),
        b"dtype": array.dtype.str,
        b"shape": list(array.shape),
    }


def pack(message: dict[str, Any]) -> bytes:
    """A message (str keys; ndarray values anywhere inside) as one msgpack frame."""
    return msgpack.packb(message, default=_encode_default, use_bin_type=True)


# ---------------------------------------------------------------------------------------------
# Decoding


class Refused:
    """An ndarray (or numpy scalar) map the decoder would not turn into an array: a refused dtype,
    a bad shape, data of the wrong length. Decoding goes on so the request's seq can still be read;
    the field's validation (get_array) then answers `bad-request` naming the key."""

    def __init__(self, reason: str):
        self.reason = reason

    def __repr__(self) -> str:
        return f"Refused({self.reason!r})"


def _decode_hook(obj: dict) -> Any:
    if b"__ndarray__" in obj:
        return _decode_array(obj)
    if b"__npgeneric__" in obj:
        dtype = obj.get(b"dtype")
        if dtype not in DTYPES:
            return Refused(f"refused scalar dtype {dtype!r}")
        value = obj.get(b"data")
        if not isinstance(value, (int, float, bool)):
            return Refused("a numpy scalar's data must be a number")
        return value
    return obj


def _decode_array(obj: dict) -> np.ndarray | Refused:
    dtype = obj.get(b"dtype")
    if not isinstance(dtype, str) or dtype not in DTYPES:
        return Refused(f"refused dtype {dtype!r} (accepted: {', '.join(sorted(DTYPES))})")
    shape = obj.get(b"shape")
    if not isinstance(shape, (list, tuple)) or not all(
        isinstance(d, int) and not isinstance(d, bool) and d >= 0 for d in shape
    ):
        return Refused(f"an array's shape must be a list of sizes, got {shape!r}")
    data = obj.get(b"data")
    if not isinstance(data, bytes):
        return Refused("an array's data must be msgpack bin")
    np_dtype = DTYPES[dtype]
    expected = math.prod(shape) * np_dtype.itemsize
    if len(data) != expected:
        return Refused(f"an array of shape {list(shape)} {dtype} needs {expected} bytes, got {len(data)}")
    # A copy: frombuffer's view is read-only and torch wants writable memory.
    return np.frombuffer(data, dtype=np_dtype).reshape(shape).copy()


def unpack(frame: Any) -> dict[str, Any]:
    """One frame as a message map; raises ProtocolError (seq unknown) when it cannot be read."""
    if isinstance(frame, str):
        raise ProtocolError(BAD_REQUEST, "text frames are not part of the protocol; send binary")
    if not isinstance(frame, (bytes, bytearray, memoryview)):
        raise ProtocolError(BAD_REQUEST, "not a binary frame")
    if len(frame) > MAX_FRAME:
        raise ProtocolError(TOO_LARGE, f"frame of {len(frame)} bytes is over the {MAX_FRAME} limit")
    try:
        message = msgpack.unpackb(bytes(frame), object_hook=_decode_hook, raw=False)
    except Exception as error:  # msgpack's errors: ExtraData, FormatError, ValueError, ...
        raise ProtocolError(BAD_REQUEST, f"not msgpack: {type(error).__name__}: {error}") from None
    if not isinstance(message, dict):
        raise ProtocolError(BAD_REQUEST, f"a frame must be a msgpack map, got {type(message).__name__}")
    return message


# ---------------------------------------------------------------------------------------------
# Validation of request fields


def request_seq(message: dict[str, Any]) -> int | None:
    """The request's seq when it has a readable one (errors carry it), else None."""
    seq = message.get("seq")
    if isinstance(seq, int) and not isinstance(seq, bool):
        return seq
    return None


def get_int(message: dict[str, Any], key: str, seq: int | None) -> int:
    value = message.get(key)
    if not isinstance(value, int) or isinstance(value, bool):
        raise ProtocolError(BAD_REQUEST, f"`{key}` must be an int, got {_kind(value)}", seq)
    return value


def get_array(
    message: dict[str, Any],
    key: str,
    dtype: str,
    shape: tuple[int | None, ...],
    seq: int | None,
    where: dict[str, Any] | None = None,
) -> np.ndarray:
    """The array at `key` (of `where`, default the message), with that dtype and shape; None in
    `shape` matches any size."""
    value = (message if where is None else where).get(key)
    if isinstance(value, Refused):
        raise ProtocolError(BAD_REQUEST, f"`{key}`: {value.reason}", seq)
    if not isinstance(value, np.ndarray):
        raise ProtocolError(BAD_REQUEST, f"`{key}` must be an ndarray ({dtype}), got {_kind(value)}", seq)
    if value.dtype.str != dtype:
        raise ProtocolError(BAD_REQUEST, f"`{key}` must be {dtype}, got {value.dtype.str}", seq)
    if len(value.shape) != len(shape) or any(
        want is not None and want != got for want, got in zip(shape, value.shape)
    ):
        expected = "[" + ", ".join("*" if d is None else str(d) for d in shape) + "]"
        raise ProtocolError(SHAPE, f"`{key}`: expected shape {expected}, got {list(value.shape)}", seq)
    return value


def _kind(value: Any) -> str:
    if value is None:
        return "nothing"
    if isinstance(value, np.ndarray):
        return f"an ndarray {value.dtype.str} {list(value.shape)}"
    return type(value).__name__


def error(code: str, message: str, seq: int | None) -> dict[str, Any]:
    return {"type": "error", "seq": seq, "code": code, "message": message}
