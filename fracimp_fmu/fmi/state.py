"""Bit-exact byte form of an FMU state snapshot (for ``fmi2SerializeFMUstate``).

A snapshot is a ``dict`` of JSON-able scalars (``info``) plus a ``dict`` of numpy arrays (``arrays``, the
core's whole state). Layout::

    MAGIC | uint32 LE header length | header (UTF-8 JSON) | raw bytes of every array, in header order

Python's JSON writes floats with ``repr`` (shortest exact round trip, NaN and inf included) and the arrays
travel as raw bytes, so a round trip is bit-exact. Decoding never unpickles anything and only accepts
numeric dtypes. Runtime module: imports only numpy and the standard library.
"""

import json
import struct

import numpy as np

__all__ = ["MAGIC", "StateFormatError", "from_bytes", "to_bytes"]

MAGIC = b"fracimp-fmu state 1\n"
_DTYPES = {"<f8", "<i8", "|b1"}
_MAX_HEADER = 1 << 24


class StateFormatError(ValueError):
    """The bytes are not a state written by :func:`to_bytes`."""


def to_bytes(info, arrays):
    """Serialise ``info`` (JSON-able dict) and ``arrays`` (``dict`` name -> numpy array)."""
    table, blobs = [], []
    for name, value in arrays.items():
        a = np.ascontiguousarray(value)
        dtype = a.dtype.newbyteorder("<") if a.dtype.byteorder not in "|<" else a.dtype
        a = a.astype(dtype, copy=False)
        if a.dtype.str not in _DTYPES:
            raise StateFormatError(f"state array {name!r} has unsupported dtype {a.dtype.str}")
        table.append([name, a.dtype.str, list(a.shape), a.nbytes])
        blobs.append(a.tobytes())
    header = json.dumps({"info": info, "arrays": table}, allow_nan=True).encode("utf-8")
    return b"".join([MAGIC, struct.pack("<I", len(header)), header, *blobs])


def from_bytes(data):
    """Inverse of :func:`to_bytes`: returns ``(info, arrays)``; raises :class:`StateFormatError`."""
    data = bytes(data)
    if not data.startswith(MAGIC) or len(data) < len(MAGIC) + 4:
        raise StateFormatError("not a fracimp-fmu FMU state (wrong magic bytes)")
    pos = len(MAGIC)
    (n,) = struct.unpack_from("<I", data, pos)
    pos += 4
    if n > _MAX_HEADER or pos + n > len(data):
        raise StateFormatError("truncated FMU state header")
    try:
        header = json.loads(data[pos : pos + n].decode("utf-8"))
        info, table = header["info"], header["arrays"]
    except (UnicodeDecodeError, json.JSONDecodeError, KeyError, TypeError) as e:
        raise StateFormatError(f"unreadable FMU state header ({type(e).__name__})") from None
    if not isinstance(info, dict) or not isinstance(table, list):
        raise StateFormatError("malformed FMU state header")
    pos += n
    arrays = {}
    for entry in table:
        try:
            name, dtype, shape, nbytes = entry
            shape = tuple(int(s) for s in shape)
            nbytes = int(nbytes)
        except (TypeError, ValueError):
            raise StateFormatError("malformed FMU state array table") from None
        if dtype not in _DTYPES or min(shape, default=0) < 0:
            raise StateFormatError(f"state array {name!r}: unsupported dtype/shape {dtype}/{shape}")
        if nbytes != int(np.prod(shape, dtype=np.int64)) * np.dtype(dtype).itemsize or pos + nbytes > len(data):
            raise StateFormatError(f"state array {name!r}: size does not match")
        flat = np.frombuffer(data[pos : pos + nbytes], dtype=dtype) if nbytes else np.zeros(0, dtype)
        arrays[str(name)] = flat.reshape(shape).copy()
        pos += nbytes
    if pos != len(data):
        raise StateFormatError("trailing bytes after the FMU state")
    return info, arrays
