"""Protobuf message -> plain Python values (dicts, lists, ints, floats, numpy arrays).

proto3's JSON mapping turns int64 into strings and tensors into base64; results handed to SDK
users should be native instead, and identical whichever transport carried them. Both clients
decode the reply into the proto message first, then call :func:`message_to_python`, so a
transport can never change what the caller sees.
"""

from __future__ import annotations

from typing import Any

from google.protobuf.descriptor import FieldDescriptor
from google.protobuf.message import Message

from uqvla_client.codec import tensor_from_pb
from uqvla_client.v1 import uncertainty_pb2 as pb

_TENSOR_NAME = pb.Tensor.DESCRIPTOR.full_name


def message_to_python(msg: Message) -> dict[str, Any]:
    """Every field, defaults included (proto3 has no presence for scalars), by snake_case name."""
    out: dict[str, Any] = {}
    for fd in msg.DESCRIPTOR.fields:
        value = getattr(msg, fd.name)
        if _is_map(fd):
            value_fd = fd.message_type.fields_by_name["value"]
            out[fd.name] = {k: _scalar_or_message(value_fd, v) for k, v in value.items()}
        elif _is_repeated(fd):
            out[fd.name] = [_scalar_or_message(fd, v) for v in value]
        elif fd.type == FieldDescriptor.TYPE_MESSAGE and not msg.HasField(fd.name):
            out[fd.name] = None
        else:
            out[fd.name] = _scalar_or_message(fd, value)
    return out


def _scalar_or_message(fd: FieldDescriptor, value: Any) -> Any:
    if fd.type == FieldDescriptor.TYPE_MESSAGE:
        if fd.message_type.full_name == _TENSOR_NAME:
            return tensor_from_pb(value, fd.name)
        return message_to_python(value)
    if fd.type == FieldDescriptor.TYPE_BYTES:
        return bytes(value)
    return value


def _is_repeated(fd: FieldDescriptor) -> bool:
    # FieldDescriptor.label is deprecated in newer protobuf; is_repeated replaces it.
    flag = getattr(fd, "is_repeated", None)
    if flag is not None:
        return bool(flag)
    return fd.label == FieldDescriptor.LABEL_REPEATED


def _is_map(fd: FieldDescriptor) -> bool:
    return (
        _is_repeated(fd)
        and fd.type == FieldDescriptor.TYPE_MESSAGE
        and fd.message_type.GetOptions().map_entry
    )
