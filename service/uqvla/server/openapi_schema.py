"""JSON Schemas of the proto messages (proto3 JSON mapping, snake_case) for the OpenAPI doc.

Derived from the message descriptors, so the HTTP document cannot drift from the wire
contract.
"""

from __future__ import annotations

from google.protobuf.descriptor import Descriptor, FieldDescriptor

_SCALARS = {
    FieldDescriptor.TYPE_DOUBLE: {"type": "number"},
    FieldDescriptor.TYPE_FLOAT: {"type": "number"},
    FieldDescriptor.TYPE_INT64: {"type": "string", "format": "int64"},  # proto3 JSON: string
    FieldDescriptor.TYPE_UINT64: {"type": "string", "format": "uint64"},
    FieldDescriptor.TYPE_INT32: {"type": "integer", "format": "int32"},
    FieldDescriptor.TYPE_UINT32: {"type": "integer", "format": "int32"},
    FieldDescriptor.TYPE_BOOL: {"type": "boolean"},
    FieldDescriptor.TYPE_STRING: {"type": "string"},
    FieldDescriptor.TYPE_BYTES: {"type": "string", "format": "byte"},
}


def _field_schema(f: FieldDescriptor, out: dict[str, dict]) -> dict:
    if f.message_type is not None and f.message_type.GetOptions().map_entry:
        value = f.message_type.fields_by_name["value"]
        return {"type": "object", "additionalProperties": _field_schema(value, out)}
    if f.type == FieldDescriptor.TYPE_MESSAGE:
        add_message(f.message_type, out)
        item = {"$ref": f"#/components/schemas/{f.message_type.name}"}
    else:
        item = dict(_SCALARS.get(f.type, {"type": "string"}))
    repeated = getattr(f, "is_repeated", None)
    is_rep = repeated if repeated is not None else f.label == FieldDescriptor.LABEL_REPEATED
    return {"type": "array", "items": item} if is_rep else item


def add_message(desc: Descriptor, out: dict[str, dict]) -> None:
    if desc.name in out:
        return
    out[desc.name] = {"type": "object"}  # placeholder first: recursive messages terminate
    out[desc.name] = {
        "type": "object",
        "properties": {f.name: _field_schema(f, out) for f in desc.fields},
    }
