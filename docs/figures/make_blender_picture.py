"""The picture of docs/generation.md: a .glb of globaldiff-export imported into Blender (PyPI
``bpy``, headless) as File > Import > glTF 2.0 does, posed at one frame and rendered with Cycles
on the CPU. An armature does not render, so each bone is drawn as a capsule along it.

    .ci/bpy/bin/python docs/figures/make_blender_picture.py MOTION.glb OUT.png [FRAME]
"""

import math
import os
import sys

import bpy
from mathutils import Vector

args = sys.argv[sys.argv.index("--") + 1 :] if "--" in sys.argv else sys.argv[1:]
glb, out = args[0], args[1]
frame = int(args[2]) if len(args) > 2 else 60
bpy.ops.wm.read_factory_settings(use_empty=True)
scene = bpy.context.scene
scene.render.fps = 30
bpy.ops.import_scene.gltf(filepath=glb)
(armature,) = [o for o in bpy.data.objects if o.type == "ARMATURE"]
scene.frame_set(frame)

body = bpy.data.materials.new("body")
body.diffuse_color = (0.23, 0.36, 0.57, 1.0)
body.use_nodes = True
body.node_tree.nodes["Principled BSDF"].inputs["Base Color"].default_value = (0.23, 0.36, 0.57, 1)
heads = []
for bone in armature.pose.bones:
    head = armature.matrix_world @ bone.head
    heads.append(head)
    if bone.parent is None:
        continue
    start = armature.matrix_world @ bone.parent.head
    along = head - start
    if along.length < 1e-4:
        continue
    radius = (
        0.012
        if (
            "index" in bone.name
            or "middle" in bone.name
            or "ring" in bone.name
            or "pinky" in bone.name
            or "thumb" in bone.name
        )
        else 0.03
    )
    bpy.ops.mesh.primitive_cylinder_add(
        radius=radius, depth=along.length, vertices=16, location=(start + head) / 2
    )
    cylinder = bpy.context.object
    cylinder.rotation_mode = "QUATERNION"
    cylinder.rotation_quaternion = Vector((0, 0, 1)).rotation_difference(along)
    cylinder.data.materials.append(body)
    bpy.ops.mesh.primitive_uv_sphere_add(
        radius=radius * 1.15, location=head, segments=16, ring_count=8
    )
    bpy.context.object.data.materials.append(body)

floor_z = min(h.z for h in heads)
centre = sum(heads, Vector()) / len(heads)
bpy.ops.mesh.primitive_plane_add(size=6, location=(centre.x, centre.y, floor_z))
floor = bpy.data.materials.new("floor")
floor.use_nodes = True
floor.node_tree.nodes["Principled BSDF"].inputs["Base Color"].default_value = (0.8, 0.8, 0.8, 1)
bpy.context.object.data.materials.append(floor)

# Blender's axes after the glTF import: z up, the body facing -y. The camera: front-left.
bpy.ops.object.camera_add(location=(centre.x + 2.3, centre.y - 4.8, centre.z + 0.5))
camera = bpy.context.object
direction = Vector((centre.x, centre.y, centre.z - 0.1)) - camera.location
camera.rotation_euler = direction.to_track_quat("-Z", "Y").to_euler()
camera.data.lens = 40
scene.camera = camera
bpy.ops.object.light_add(type="SUN", rotation=(math.radians(50), 0, math.radians(30)))
bpy.context.object.data.energy = 3.0
world = bpy.data.worlds.new("world")
world.use_nodes = True
world.node_tree.nodes["Background"].inputs["Color"].default_value = (1, 1, 1, 1)
world.node_tree.nodes["Background"].inputs["Strength"].default_value = 0.6
scene.world = world

scene.render.engine = "CYCLES"
scene.cycles.device = "CPU"
scene.cycles.samples = 24
scene.render.resolution_x, scene.render.resolution_y = 960, 540
scene.render.filepath = out
bpy.ops.render.render(write_still=True)
print("wrote", out)
sys.stdout.flush()
os._exit(0)  # bpy 4.2 as a module can crash in its teardown after a glTF import
