"""Rigged bodies made in Blender as an artist makes them (bpy only): the robustness corpus's bodies
(bench/corpus.py) and the Blender tests' first rig.

Each body function adds its body at size 1 to the open (empty) scene and returns (object, bones); :func:`rig`
parents it to an armature of those bones With Automatic Weights and keys the issue's bend.
"""

import math

import numpy as np

FRAMES = 24
"""Keyed frames 1..24, as in the issue's reference case."""


def cylinder():
    """The issue's reference: Add > Mesh > Cylinder (32 vertices, radius 0.3, depth 3) at z = 1.5, subdivided with
    12 cuts; bones 0 -> 1 -> 2 -> 3 along Z."""
    import bpy

    bpy.ops.mesh.primitive_cylinder_add(vertices=32, radius=0.3, depth=3, location=(0, 0, 1.5))
    body = bpy.context.object
    body.name = "Arm"
    bpy.ops.object.mode_set(mode='EDIT')
    bpy.ops.mesh.select_all(action='SELECT')
    bpy.ops.mesh.subdivide(number_cuts=12)
    bpy.ops.object.mode_set(mode='OBJECT')
    return body, _chain(["Bone", "Bone.1", "Bone.2"], [(0, 0, z) for z in range(4)])


def _chain(names, points):
    """Bones (name, head, tail, parent index) joining ``points`` in order."""
    return [(n, points[i], points[i + 1], i - 1 if i else None) for i, n in enumerate(names)]


def _along_z():
    """Three bones along Z through a body of radius 1 (its poles at +-1), 0.1 inside it at each end."""
    return _chain(["Lower", "Middle", "Upper"], [(0, 0, z) for z in (-0.9, -0.3, 0.3, 0.9)])


def _uvsphere():
    """Add > Mesh > UV Sphere as it comes (32 segments, 16 rings, radius 1); three bones along Z."""
    import bpy

    bpy.ops.mesh.primitive_uv_sphere_add(segments=32, ring_count=16, radius=1)
    return bpy.context.object, _along_z()


def _icosphere():
    """An ico sphere of radius 1 subdivided 4 times; three bones along Z."""
    import bpy

    bpy.ops.mesh.primitive_ico_sphere_add(subdivisions=4, radius=1)  # 1280 triangles (1 is the icosahedron)
    return bpy.context.object, _along_z()


def _torus():
    """A torus (major radius 1, minor 0.25) and 6 bones round its ring: chords of 60 degrees, whose middles
    (0.87 from the centre) stay inside the tube (0.75 .. 1.25)."""
    import bpy

    bpy.ops.mesh.primitive_torus_add(major_radius=1, minor_radius=0.25, major_segments=48, minor_segments=12)
    ring = [(math.cos(a), math.sin(a), 0) for a in np.radians(np.arange(0, 361, 60))]
    return bpy.context.object, _chain([f"Ring.{i}" for i in range(6)], ring)


def _suzanne():
    """Suzanne (size 2: 2.73 wide with her ears, eyes separate pieces) and 3 bones ear to ear, through the
    ears' middle (y 0.45, z 0.25)."""
    import bpy

    bpy.ops.mesh.primitive_monkey_add(size=2)
    return bpy.context.object, _chain(["Ear.R", "Head", "Ear.L"], [(x, 0.45, 0.25) for x in (-1.25, -0.45, 0.45, 1.25)])


def _union(body, others):
    """Make mesh object ``body`` the union of itself and ``others`` (Boolean, exact solver), which are deleted."""
    import bpy
    from mathutils import Matrix

    for obj in [body] + others:
        obj.data.transform(obj.matrix_basis)  # the objects' own transforms into their vertices
        obj.matrix_basis = Matrix.Identity(4)
    for obj in others:
        union = body.modifiers.new("Union", 'BOOLEAN')
        union.operation, union.solver, union.object = 'UNION', 'EXACT', obj
    evaluated = body.evaluated_get(bpy.context.evaluated_depsgraph_get())
    body.modifiers.clear()
    body.data = bpy.data.meshes.new_from_object(evaluated)
    for obj in others:
        bpy.data.objects.remove(obj)


def _animal():
    """A low-poly game animal: a body, neck, head, four legs and a tail, each a low-poly sphere stretched into
    shape, unioned into one piece of about 600 triangles (as a game asset is, before a flat-shaded export splits
    them all apart). Bones: two along the back, the neck and head, the tail, a leg at each corner."""
    import bpy

    def blob(segments, rings, location, scale, rotation=(0, 0, 0)):
        bpy.ops.mesh.primitive_uv_sphere_add(segments=segments, ring_count=rings, radius=1, location=location,
                                             scale=scale, rotation=rotation)
        return bpy.context.object

    body = blob(12, 8, (0, 0, 1.0), (0.75, 0.3, 0.3))
    others = [blob(8, 6, (0.8, 0, 1.4), (0.14, 0.12, 0.35), (0, 0.6, 0)),  # the neck
              blob(8, 6, (1.05, 0, 1.75), (0.28, 0.16, 0.16)),  # the head
              blob(8, 6, (-0.95, 0, 1.15), (0.35, 0.06, 0.06), (0, -0.4, 0))]  # the tail
    others += [blob(8, 8, (x, y, 0.5), (0.08, 0.08, 0.5)) for x in (0.5, -0.5) for y in (0.15, -0.15)]
    _union(body, others)
    body.name = body.data.name = "Animal"
    back = [("Back", (-0.6, 0, 1.0), (0.1, 0, 1.0), None), ("Front", (0.1, 0, 1.0), (0.7, 0, 1.15), 0),
            ("Neck", (0.7, 0, 1.15), (1.05, 0, 1.75), 1), ("Tail", (-0.6, 0, 1.05), (-1.3, 0, 1.3), 0)]
    legs = [(f"Leg.{i}", (x, y, 0.85), (x, y, 0.02), 0 if x < 0 else 1)
            for i, (x, y) in enumerate((x, y) for x in (0.5, -0.5) for y in (0.15, -0.15))]
    return body, back + legs


def _character():
    """A small character of primitives: a torso (a squashed sphere), head, arms and legs unioned into one piece
    (Boolean, exact solver), then two eyes and two ears joined to it as separate pieces, half sunk into the head.
    Bones: spine, head, an arm and a leg each side."""
    import bpy

    add = bpy.ops.mesh
    add.primitive_uv_sphere_add(radius=1, location=(0, 0, 1.3), scale=(0.45, 0.3, 0.6))
    body = bpy.context.object
    add.primitive_uv_sphere_add(radius=0.32, location=(0, 0, 2.15))
    limbs = [bpy.context.object]
    for side in (1, -1):
        add.primitive_cylinder_add(radius=0.1, depth=0.9, location=(0.75 * side, 0, 1.5), rotation=(0, math.pi / 2, 0))
        limbs.append(bpy.context.object)
        add.primitive_cylinder_add(radius=0.13, depth=1.0, location=(0.2 * side, 0, 0.55))
        limbs.append(bpy.context.object)
    _union(body, limbs)
    pieces = []
    for side in (1, -1):
        add.primitive_uv_sphere_add(segments=16, ring_count=8, radius=0.06, location=(0.12 * side, -0.29, 2.22))
        pieces.append(bpy.context.object)
        add.primitive_uv_sphere_add(segments=16, ring_count=8, radius=0.1, location=(0.25 * side, 0, 2.4),
                                    scale=(1, 0.4, 1))
        pieces.append(bpy.context.object)
    bpy.ops.object.select_all(action='DESELECT')
    for obj in [body] + pieces:
        obj.select_set(True)
    bpy.context.view_layer.objects.active = body
    bpy.ops.object.join()
    body.name = body.data.name = "Body"
    spine = [("Spine", (0, 0, 0.9), (0, 0, 1.8), None), ("Head", (0, 0, 1.8), (0, 0, 2.5), 0)]
    limb_bones = [(f"{limb}.{'L' if side > 0 else 'R'}", head, tail, 0)
                  for side in (1, -1)
                  for limb, head, tail in (("Arm", (0.35 * side, 0, 1.5), (1.2 * side, 0, 1.5)),
                                           ("Leg", (0.2 * side, 0, 0.9), (0.2 * side, 0, 0.05)))]
    return body, spine + limb_bones


BODIES = {"cylinder": cylinder, "uvsphere": _uvsphere, "icosphere": _icosphere, "torus": _torus,
          "suzanne": _suzanne, "character": _character, "animal": _animal}
"""Body name: a function adding the body at size 1 to the empty scene, returning (object, bones)."""


def rig(body, bones):
    """An armature "Rig" of ``bones`` (name, head, tail, parent index), ``body`` parented to it With Automatic
    Weights, each bone i keyed on frames 1..FRAMES with the issue's bend. Returns the armature."""
    import bpy
    from mathutils import Vector

    bpy.ops.object.armature_add(location=(0, 0, 0))
    armature = bpy.context.object
    armature.name = "Rig"
    bpy.ops.object.mode_set(mode='EDIT')
    made = []
    for i, (name, head, tail, parent) in enumerate(bones):
        bone = armature.data.edit_bones[0] if i == 0 else armature.data.edit_bones.new(name)
        bone.name, bone.head, bone.tail = name, head, tail
        if parent is not None:
            bone.parent = made[parent]
            bone.use_connect = (made[parent].tail - Vector(head)).length < 1e-9
        made.append(bone)
    bpy.ops.object.mode_set(mode='OBJECT')
    bpy.ops.object.select_all(action='DESELECT')
    body.select_set(True)
    armature.select_set(True)
    bpy.context.view_layer.objects.active = armature
    bpy.ops.object.parent_set(type='ARMATURE_AUTO')
    scene = bpy.context.scene
    scene.frame_start, scene.frame_end = 1, FRAMES
    for i, (name, *_) in enumerate(bones):
        pose = armature.pose.bones[name]
        pose.rotation_mode = 'XYZ'
        for f in range(1, FRAMES + 1):
            pose.rotation_euler = (0.6 * math.sin(f / 4 + i), 0, 0.3 * math.cos(f / 5 + i))
            pose.keyframe_insert("rotation_euler", frame=f)
    return armature


def scale(body, armature, factor):
    """Scale the rigged body's vertices and place, and its bones, by ``factor`` (the keyed rotations stay)."""
    import bpy
    from mathutils import Matrix

    body.data.transform(Matrix.Scale(factor, 4))
    body.location = body.location * factor  # its parent, the armature, sits at the origin
    bpy.context.view_layer.objects.active = armature
    bpy.ops.object.mode_set(mode='EDIT')
    ends = [(bone, bone.head * factor, bone.tail * factor) for bone in armature.data.edit_bones]  # before any moves:
    for bone, head, tail in ends:  # a connected child's head may follow its parent's tail
        bone.head, bone.tail = head, tail
    bpy.ops.object.mode_set(mode='OBJECT')
