"""Benchmark objects: procedural meshes, the catalog of splits, and loaders."""
from .catalog import (ObjectSpec, benchmark_objects, category_from_name, folder_objects, gpnet_objects, make_solid,
                      pretraining_shapes, write_objects)
from .loader import (ObjectLoadError, load_collision_parts, load_object, load_object_folder,
                     object_mass, read_obj_parts, urdf_meshes)
from .procedural import CATEGORIES, SHIFT_CATEGORIES, make_object, rest_on_table

__all__ = [
    "CATEGORIES", "SHIFT_CATEGORIES", "ObjectSpec", "ObjectLoadError", "benchmark_objects", "category_from_name",
    "folder_objects", "gpnet_objects",
    "load_collision_parts", "load_object", "load_object_folder", "make_object", "make_solid", "object_mass",
    "pretraining_shapes", "read_obj_parts", "rest_on_table", "urdf_meshes", "write_objects",
]
