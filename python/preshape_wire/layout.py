"""Prints the size, alignment and field offsets of every structure as JSON (``python -m
preshape_wire.layout``), for the test that compares them with the Rust types."""

import ctypes
import json

from . import msg


def layout():
    out = {}
    for cls in msg.STRUCTURES:
        fields = {name: getattr(cls, name).offset for name, _ in cls._fields_}
        out[cls.__name__] = {"size": ctypes.sizeof(cls), "align": ctypes.alignment(cls), "fields": fields}
        if hasattr(cls, "TYPE_NAME"):
            out[cls.__name__]["type_name"] = cls.type_name()
    return out


if __name__ == "__main__":
    print(json.dumps({"layout_version": msg.LAYOUT_VERSION, "joint_names": list(msg.JOINT_NAMES), "types": layout()}, indent=1))
