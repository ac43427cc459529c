"""Run by Blender's Python (PyPI ``bpy``, in a venv of its own), not by pytest: import a .bvh or
.glb the way a user does (File > Import), and print what Blender made of it as JSON: the
armature's bone count, its action's frame range, and chosen bones' world head positions at chosen
frames (Blender's axes: z up).

    <bpy venv>/bin/python tests/blender_import.py FILE bvh|glb FPS BONE,BONE,... FRAME,FRAME,...
"""

import json
import os
import sys

import bpy

path, kind, fps, bones, frames = sys.argv[-5:]
bpy.ops.wm.read_factory_settings(use_empty=True)
bpy.context.scene.render.fps = int(fps)
if kind == "bvh":
    bpy.ops.import_anim.bvh(
        filepath=path, global_scale=1.0, frame_start=1, use_fps_scale=False,
        update_scene_fps=False, update_scene_duration=True,
    )  # fmt: skip
else:
    bpy.ops.import_scene.gltf(filepath=path)
(armature,) = [o for o in bpy.data.objects if o.type == "ARMATURE"]
action = armature.animation_data.action
positions = {}
for frame in (int(f) for f in frames.split(",")):
    bpy.context.scene.frame_set(frame)
    positions[frame] = {
        name: list(armature.matrix_world @ armature.pose.bones[name].head)
        for name in bones.split(",")
    }
print("BLENDER " + json.dumps({
    "bones": len(armature.pose.bones), "frame_range": list(action.frame_range),
    "positions": positions, "version": bpy.app.version_string,
}))  # fmt: skip
sys.stdout.flush()
# bpy 4.2 as a module can crash in its own teardown after a glTF import (exit status -11, once
# everything above is done and printed): leave without it.
os._exit(0)
