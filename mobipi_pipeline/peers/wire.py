"""Messages between this project and a policy served in a peer's own environment (``peers/*_policy_server.py``):
length-prefixed pickles of plain Python values, with every numpy array sent as (dtype, shape, bytes), so the two
environments need not share a numpy version (a numpy 2 pickle names modules numpy 1 does not have)."""

from __future__ import annotations

import pickle
import struct

import numpy as np

_ND = "__ndarray__"


def _pack(obj):
    if isinstance(obj, np.ndarray):
        a = np.ascontiguousarray(obj)
        return {_ND: (a.dtype.str, a.shape, a.tobytes())}
    if isinstance(obj, np.generic):
        return obj.item()
    if isinstance(obj, dict):
        return {k: _pack(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return type(obj)(_pack(v) for v in obj)
    return obj


def _unpack(obj):
    if isinstance(obj, dict):
        if _ND in obj and len(obj) == 1:
            dtype, shape, raw = obj[_ND]
            return np.frombuffer(raw, dtype=np.dtype(dtype)).reshape(shape).copy()
        return {k: _unpack(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return type(obj)(_unpack(v) for v in obj)
    return obj


def send(stream, obj) -> None:
    data = pickle.dumps(_pack(obj), protocol=4)
    stream.write(struct.pack("<Q", len(data)) + data)
    stream.flush()


def recv(stream):
    """The next message, or EOFError where the other side has gone."""
    head = stream.read(8)
    if len(head) < 8:
        raise EOFError("the other side closed the pipe")
    (n,) = struct.unpack("<Q", head)
    data = stream.read(n)
    if len(data) < n:
        raise EOFError("the other side closed the pipe mid-message")
    return _unpack(pickle.loads(data))
