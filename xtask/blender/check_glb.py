# Run by `cargo xtask check-blender` inside Blender (background mode): imports one GLB with Blender's own glTF
# add-on and prints what it made as one JSON line (prefix LIFELIKE-BLENDER); the xtask compares the figures
# with the file's own and decides. Usage: blender -b --factory-startup --python check_glb.py -- FILE.glb
import json
import math
import sys

import numpy as np

# Debian's Blender 3.4 glTF importer still uses np.bool, which numpy 1.24 removed (a known importer bug).
np.bool = bool

import bpy  # noqa: E402

path = sys.argv[sys.argv.index("--") + 1]
bpy.ops.wm.read_factory_settings(use_empty=True)
bpy.ops.import_scene.gltf(filepath=path)

armatures = [o for o in bpy.data.objects if o.type == "ARMATURE"]
meshes = [o for o in bpy.data.objects if o.type == "MESH"]
skinned = [m for m in meshes if any(md.type == "ARMATURE" and md.object is not None for md in m.modifiers)]
report = {
    "armatures": len(armatures),
    "bones": [len(a.data.bones) for a in armatures],
    "meshes": len(meshes),
    "skinned_meshes": len(skinned),
    "actions": sorted(a.name for a in bpy.data.actions),
}


def evaluated_vertices(obj):
    """World-space vertices of the mesh as the depsgraph deforms it now (armature applied), as an (n, 3) array."""
    depsgraph = bpy.context.evaluated_depsgraph_get()
    ev = obj.evaluated_get(depsgraph)
    me = ev.to_mesh()
    co = np.empty(len(me.vertices) * 3)
    me.vertices.foreach_get("co", co)
    ev.to_mesh_clear()
    co = co.reshape(-1, 3)
    m = np.array(ev.matrix_world)
    return co @ m[:3, :3].T + m[:3, 3]


def height(v):
    # Blender is Z up (the importer turns glTF's Y up into Z).
    return float(v[:, 2].max() - v[:, 2].min()) if len(v) else 0.0


if len(armatures) == 1 and len(skinned) == 1:
    arm, mesh = armatures[0], skinned[0]
    arm.data.pose_position = "REST"
    rest = evaluated_vertices(mesh)
    report["vertices"] = len(rest)
    report["rest_height_m"] = height(rest)
    report["rest_finite"] = bool(np.isfinite(rest).all())
    arm.data.pose_position = "POSE"
    if arm.animation_data is None:
        arm.animation_data_create()
    scene = bpy.context.scene
    clips = []
    for action in bpy.data.actions:
        arm.animation_data.action = action
        start, end = action.frame_range
        frames = sorted({int(round(start + (end - start) * k / 4)) for k in range(5)})
        finite, heights, moved, travel = True, [], 0, 0.0
        first = None
        for f in frames:
            scene.frame_set(f)
            v = evaluated_vertices(mesh)
            finite = finite and bool(np.isfinite(v).all())
            heights.append(height(v))
            bones = np.array([np.array(b.matrix).ravel() for b in arm.pose.bones])
            if first is None:
                first, first_v = bones, v
            else:
                moved = max(moved, int((np.abs(bones - first).max(axis=1) > 1e-4).sum()))
                travel = max(travel, float(np.linalg.norm(v - first_v, axis=1).max()))
        clips.append({
            "action": action.name,
            "frames": frames,
            "finite": finite,
            "min_height_m": min(heights),
            "max_height_m": max(heights),
            "bones_moving": moved,
            "max_vertex_travel_m": travel if math.isfinite(travel) else None,
        })
    report["clips"] = clips
print("LIFELIKE-BLENDER " + json.dumps(report), flush=True)
