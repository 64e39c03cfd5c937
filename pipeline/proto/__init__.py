"""The contract's protobuf messages: their names, the passages' columns and the descriptor.

:data:`FILE_DESCRIPTOR_SET` is the serialized ``FileDescriptorSet`` of ``rotorscope/bench.proto``
(the text beside this module) that recordings carry as their channels' schema data, kept here as
bytes so that a replay does not import protobuf (30-40 ms); :mod:`pipeline.proto.runtime` builds
it with protobuf (``tests/test_codec.py`` compares the two). :data:`SampleChunkMsg` and
:data:`BladePassagesMsg`, the protobuf runtime classes, come from there on first use.
"""

SAMPLE_CHUNK = "rotorscope.SampleChunk"
BLADE_PASSAGES = "rotorscope.BladePassages"

FILE_DESCRIPTOR_SET: bytes = bytes.fromhex(
    "0ace030a16726f746f7273636f70652f62656e63682e70726f746f120a726f746f7273636f706522b2010a0b53616d70"
    "6c654368756e6b12130a0574305f6e73180120012803520474304e7312170a07726174655f687a180220012801520672"
    "617465487a12120a04756e69741803200128095204756e6974121f0a0b73616d706c65735f663634180420032801520a"
    "73616d706c6573463634121f0a0b73616d706c65735f663332180520032802520a73616d706c6573463332121f0a0b73"
    "616d706c65735f69333218062003280f520a73616d706c657349333222ea010a0d426c61646550617373616765731211"
    "0a04745f6e731801200328105203744e7312140a05626c6164651802200328055205626c616465121e0a0a7265766f6c"
    "7574696f6e180320032803520a7265766f6c7574696f6e121d0a0a636f64655f626c6164651804200328015209636f64"
    "65426c61646512190a08636f64655f6761701805200328015207636f6465476170121d0a0a64656c74615f636f646518"
    "0620032801520964656c7461436f646512210a0c636c656172616e63655f6d6d180720032801520b636c656172616e63"
    "654d6d12140a05666c61677318082003280d5205666c616773620670726f746f33"
)

# BladePassages column name -> numpy dtype, in field order
PASSAGE_FIELDS = {"t_ns": "<i8", "blade": "<i4", "revolution": "<i8", "code_blade": "<f8",
                  "code_gap": "<f8", "delta_code": "<f8", "clearance_mm": "<f8", "flags": "<u4"}


def __getattr__(name: str):
    """``SampleChunkMsg`` and ``BladePassagesMsg``, from :mod:`pipeline.proto.runtime`."""
    if name in ("SampleChunkMsg", "BladePassagesMsg"):
        from . import runtime
        return getattr(runtime, name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
