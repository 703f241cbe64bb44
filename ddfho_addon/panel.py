"""The "DDF-HO" tab of the 3D View's sidebar."""

from __future__ import annotations

import bpy

from .operators_reconstruct import DDFHO_OT_reconstruct


class DDFHO_PT_main(bpy.types.Panel):
    bl_label = "DDF-HO"
    bl_idname = "DDFHO_PT_main"
    bl_space_type = "VIEW_3D"
    bl_region_type = "UI"
    bl_category = "DDF-HO"

    def draw(self, context):
        layout = self.layout
        props = context.scene.ddfho
        status = context.window_manager.ddfho_status

        box = layout.box()
        box.label(text="Reference", icon="IMAGE_DATA")
        box.prop(props, "image_source", expand=True)
        box.prop(props, "image_path" if props.image_source == "FILE" else "image")
        box.prop(props, "camera")
        box.operator("ddfho.set_reference", icon="CAMERA_DATA")

        box = layout.box()
        box.label(text="Hand", icon="VIEW_PAN")
        box.prop(props, "armature")
        row = box.row(align=True)
        row.operator("ddfho.add_hand", icon="ADD")
        row.operator_menu_enum("ddfho.hand_preset", "preset", text="Preset")
        box.operator("ddfho.detect_hand", icon="VIEWZOOM")

        box = layout.box()
        box.label(text="Reconstruct", icon="MESH_ICOSPHERE")
        box.prop(props, "quality")
        box.prop(props, "checkpoint")
        if status.running:
            box.progress(factor=status.progress, type="BAR", text=f"{status.stage} {status.progress:.0%}")
            box.operator("ddfho.cancel", icon="CANCEL")
        else:
            box.operator(DDFHO_OT_reconstruct.bl_idname, icon="PLAY")
            if status.message:
                box.label(text=status.message)


def register() -> None:
    bpy.utils.register_class(DDFHO_PT_main)


def unregister() -> None:
    bpy.utils.unregister_class(DDFHO_PT_main)
