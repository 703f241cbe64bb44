"""Per-scene inputs of the DDF-HO panel (``scene.ddfho``) and the run's live status
(``window_manager.ddfho_status``, which is not saved with the file)."""


import bpy
from bpy.props import BoolProperty, EnumProperty, FloatProperty, PointerProperty, StringProperty
from ddfho.quality import DEFAULT_QUALITY, QUALITY_PRESETS

QUALITIES = tuple((name, p.label, p.description) for name, p in QUALITY_PRESETS.items())


def _is_armature(self, obj) -> bool:
    return obj.type == "ARMATURE"


def _is_camera(self, obj) -> bool:
    return obj.type == "CAMERA"


class DDFHO_PG_inputs(bpy.types.PropertyGroup):
    image_source: EnumProperty(name="Source", items=(("FILE", "File", "An image file on disk"),
                                                     ("IMAGE", "Loaded Image", "An image already in the file")),
                               default="FILE")
    image_path: StringProperty(name="Image", subtype="FILE_PATH", description="Reference photo (PNG, JPEG, ...)")
    image: PointerProperty(name="Image", type=bpy.types.Image, description="Reference image loaded in Blender")
    armature: PointerProperty(name="Hand", type=bpy.types.Object, poll=_is_armature,
                              description="Hand armature with MANO bones (Add Hand makes one)")
    camera: PointerProperty(name="Camera", type=bpy.types.Object, poll=_is_camera,
                            description="Camera the photo was taken with (empty: the scene camera)")
    quality: EnumProperty(name="Quality", items=QUALITIES, default=DEFAULT_QUALITY)
    checkpoint: StringProperty(name="Checkpoint", subtype="FILE_PATH",
                               description="Use this checkpoint instead of the one in the preferences")


class DDFHO_PG_status(bpy.types.PropertyGroup):
    running: BoolProperty(default=False)
    progress: FloatProperty(default=0.0, min=0.0, max=1.0, subtype="FACTOR")
    stage: StringProperty(default="")
    message: StringProperty(default="")
    cancel_requested: BoolProperty(default=False)


_CLASSES = (DDFHO_PG_inputs, DDFHO_PG_status)


_register_classes, _unregister_classes = bpy.utils.register_classes_factory(_CLASSES)


def register() -> None:
    _register_classes()
    bpy.types.Scene.ddfho = PointerProperty(type=DDFHO_PG_inputs)
    bpy.types.WindowManager.ddfho_status = PointerProperty(type=DDFHO_PG_status)


def unregister() -> None:
    del bpy.types.WindowManager.ddfho_status
    del bpy.types.Scene.ddfho
    _unregister_classes()
