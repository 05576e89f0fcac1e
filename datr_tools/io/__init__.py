"""Reading and writing frames, clouds, meshes and tables, always atomically."""

from datr_tools.io.atomic import atomic_path, write_json_atomic

__all__ = ["atomic_path", "write_json_atomic"]
