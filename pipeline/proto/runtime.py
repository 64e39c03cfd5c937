"""The contract's protobuf messages built with the protobuf runtime from a descriptor (no generated
code, no protoc): the ``FileDescriptorSet`` of ``rotorscope/bench.proto`` (the text beside this
module) and the runtime classes of its two messages. Imported only where they are used (the
codec's fallback for unusual encodings, tests, benchmarks): importing protobuf costs 30-40 ms of
every command's start-up.
"""

from google.protobuf import descriptor_pb2, descriptor_pool, message_factory

from . import BLADE_PASSAGES, SAMPLE_CHUNK

F = descriptor_pb2.FieldDescriptorProto

# (name, number, type, repeated) in the order of bench.proto
_MESSAGES = {
    "SampleChunk": [
        ("t0_ns", 1, F.TYPE_INT64, False),
        ("rate_hz", 2, F.TYPE_DOUBLE, False),
        ("unit", 3, F.TYPE_STRING, False),
        ("samples_f64", 4, F.TYPE_DOUBLE, True),
        ("samples_f32", 5, F.TYPE_FLOAT, True),
        ("samples_i32", 6, F.TYPE_SFIXED32, True),
    ],
    "BladePassages": [
        ("t_ns", 1, F.TYPE_SFIXED64, True),
        ("blade", 2, F.TYPE_INT32, True),
        ("revolution", 3, F.TYPE_INT64, True),
        ("code_blade", 4, F.TYPE_DOUBLE, True),
        ("code_gap", 5, F.TYPE_DOUBLE, True),
        ("delta_code", 6, F.TYPE_DOUBLE, True),
        ("clearance_mm", 7, F.TYPE_DOUBLE, True),
        ("flags", 8, F.TYPE_UINT32, True),
    ],
}


def _file_proto() -> descriptor_pb2.FileDescriptorProto:
    fp = descriptor_pb2.FileDescriptorProto(name="rotorscope/bench.proto", package="rotorscope",
                                            syntax="proto3")
    for msg, fields in _MESSAGES.items():
        m = fp.message_type.add(name=msg)
        for name, number, typ, repeated in fields:
            m.field.add(name=name, number=number, type=typ, json_name=_camel(name),
                        label=F.LABEL_REPEATED if repeated else F.LABEL_OPTIONAL)
    return fp


def _camel(name: str) -> str:
    head, *rest = name.split("_")
    return head + "".join(p.capitalize() for p in rest)


_FILE = _file_proto()
#: what :data:`pipeline.proto.FILE_DESCRIPTOR_SET` holds, serialized here by protobuf
FILE_DESCRIPTOR_SET: bytes = descriptor_pb2.FileDescriptorSet(file=[_FILE]).SerializeToString()

_pool = descriptor_pool.DescriptorPool()
_pool.Add(_FILE)
SampleChunkMsg = message_factory.GetMessageClass(_pool.FindMessageTypeByName(SAMPLE_CHUNK))
BladePassagesMsg = message_factory.GetMessageClass(_pool.FindMessageTypeByName(BLADE_PASSAGES))
